//! `columba plot`: figures from a run directory or a compare directory (columba-plot).
use super::{EXIT_OK, Failure};
use columba_plot::Format;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A run directory (`columba sim --out DIR`) or a compare directory (`columba compare --out DIR`).
    pub dir: PathBuf,
    /// Where to write the figures (default: DIR itself).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Image format.
    #[arg(long, value_enum, default_value = "png")]
    pub format: FormatArg,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum FormatArg {
    Png,
    Svg,
}

pub fn run(a: Args) -> Result<u8, Failure> {
    if !a.dir.is_dir() {
        return Err(Failure::bad_input(anyhow::anyhow!("{}: not a directory", a.dir.display())));
    }
    let format = match a.format {
        FormatArg::Png => Format::Png,
        FormatArg::Svg => Format::Svg,
    };
    let out = a.out.clone().unwrap_or_else(|| a.dir.clone());
    let written = columba_plot::plot_dir(&a.dir, &out, format).map_err(Failure::bad_input)?;
    for p in written {
        println!("{}", p.display());
    }
    Ok(EXIT_OK)
}
