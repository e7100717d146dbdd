//! `columba scenario generate forest|trap --seed S [--out FILE]`: a seeded random scenario as a
//! valid TOML file (src/scenario/generate.rs), to fly layouts the controller was never traced on.
use super::{EXIT_OK, Failure};
use columba_world::scenario::generate::{Kind, generate, to_toml};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: Sub,
}

#[derive(clap::Subcommand)]
pub enum Sub {
    /// Write a random forest (50 UAVs, 30 cylinders) or a random concave trap (10 UAVs).
    Generate(GenerateArgs),
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum KindArg {
    Forest,
    Trap,
}

#[derive(clap::Args)]
pub struct GenerateArgs {
    /// What to generate.
    #[arg(value_enum)]
    pub kind: KindArg,
    /// Seed of the layout: the same seed gives the same file.
    #[arg(long)]
    pub seed: u64,
    /// Write the scenario here (default: standard output).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<u8, Failure> {
    match a.command {
        Sub::Generate(g) => {
            let kind = match g.kind {
                KindArg::Forest => Kind::Forest,
                KindArg::Trap => Kind::Trap,
            };
            let s = generate(kind, g.seed).map_err(Failure::runtime)?;
            let text = to_toml(&s, kind, g.seed).map_err(Failure::runtime)?;
            match g.out {
                Some(p) => std::fs::write(&p, text)
                    .map_err(|e| Failure::bad_input(anyhow::anyhow!("--out {}: {e}", p.display())))?,
                None => print!("{text}"),
            }
            Ok(EXIT_OK)
        }
    }
}
