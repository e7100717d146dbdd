//! `columba`: one binary, one subcommand per file in `cli/`.
mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
