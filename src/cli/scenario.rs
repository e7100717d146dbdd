//! `columba scenario generate forest|trap [--shape u|v|l|canyon] --seed S [--out FILE]`: a seeded random scenario as a
//! valid TOML file (src/scenario/generate.rs), to fly layouts the controller was never traced on.
use super::{EXIT_OK, Failure};
use columba_world::scenario::generate::{Kind, Shape, generate, to_toml};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: Sub,
}

#[derive(clap::Subcommand)]
pub enum Sub {
    /// Write a random forest (50 UAVs, 30 cylinders) or a random concave trap (10 UAVs): a U or
    /// a V, or one of the shape asked for.
    Generate(GenerateArgs),
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum KindArg {
    Forest,
    Trap,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum ShapeArg {
    /// Two arms and a back wall: depth 100-300 m, width 200-500 m.
    U,
    /// Two walls meeting at an apex: depth 100-300 m, mouth 200-500 m.
    V,
    /// One arm and a back wall: depth 100-300 m, back wall 200-500 m.
    L,
    /// A dead-end corridor: depth 300-600 m, width 100-200 m.
    Canyon,
}

#[derive(clap::Args)]
pub struct GenerateArgs {
    /// What to generate.
    #[arg(value_enum)]
    pub kind: KindArg,
    /// Traps only: the shape (walls of touching cylinders, or of boxes except for a V).
    #[arg(long, value_enum)]
    pub shape: Option<ShapeArg>,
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
            let kind = match (g.kind, g.shape) {
                (KindArg::Forest, None) => Kind::Forest,
                (KindArg::Forest, Some(_)) => {
                    return Err(Failure::bad_input(anyhow::anyhow!("--shape is for traps, not forests")));
                }
                (KindArg::Trap, None) => Kind::Trap,
                (KindArg::Trap, Some(s)) => Kind::Shaped(match s {
                    ShapeArg::U => Shape::U,
                    ShapeArg::V => Shape::V,
                    ShapeArg::L => Shape::L,
                    ShapeArg::Canyon => Shape::Canyon,
                }),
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
