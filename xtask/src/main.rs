//! `cargo xtask`: the project's automation (see `cargo xtask --help`).
//!
//! - `reproduce-figures`: the paper's Figures 3 and 4 and Table 1 from nothing (JSON
//!   Lines of finished runs, CSV tables, SVG and PNG plots, the highway's table,
//!   picture and animations).
//! - `prop`: the property tests of the paper's bounds at a high case count.
//! - `bench`: the criterion benchmarks of the planners; `bench --vs-python` times the
//!   CLI against a numpy/scipy reference on the same gridworld file.
//! - `scale`: time and peak memory of `apprentice solve` and `apprentice learn` as whole
//!   processes on gridworlds of growing size, with a table, CSV and log-log plot.

mod bench;
mod figures;
mod plot;
mod prop;
mod scale;
mod table1;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "cargo xtask", about = "apprentice project automation")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Regenerates Figures 3 and 4 and Table 1 of the paper into DIR (default docs/figures).
    ReproduceFigures(figures::Args),
    /// Runs the criterion benchmarks of the planners (crates/solvers/benches), or with
    /// --vs-python the side-by-side comparison with a numpy/scipy reference.
    Bench {
        /// Time `apprentice learn` against a numpy/scipy reference on the same file.
        #[arg(long)]
        vs_python: bool,
    },
    /// Runs the property tests of the paper's bounds at a high case count
    /// (docs/verification.md).
    Prop {
        /// Cases per property (default: each property's own high count).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        cases: Option<u32>,
    },
    /// Times `apprentice solve` and `apprentice learn` (whole processes, with peak memory)
    /// on gridworlds of growing size into DIR (default target/scale).
    Scale(scale::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::ReproduceFigures(args) => figures::reproduce(&args),
        Command::Bench { vs_python: true } => bench::vs_python(&workspace_root()),
        Command::Bench { vs_python: false } => bench(),
        Command::Prop { cases } => prop::run(cases),
        Command::Scale(args) => scale::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}

fn bench() -> Result<(), String> {
    let status = std::process::Command::new(cargo())
        .args(["bench", "-p", "solvers"])
        .current_dir(workspace_root())
        .status()
        .map_err(|e| format!("running cargo bench: {e}"))?;
    if status.success() { Ok(()) } else { Err(format!("cargo bench failed ({status})")) }
}

/// The cargo that runs xtask (`$CARGO`), else `cargo` from the path.
fn cargo() -> std::ffi::OsString {
    std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into())
}

/// The binary `cargo build --profile dist --bin apprentice` writes: under
/// `$CARGO_TARGET_DIR` when it is set (relative to the workspace root, where the builds
/// run), else under the workspace's `target`.
fn dist_apprentice() -> PathBuf {
    let root = workspace_root();
    let target = std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), |dir| root.join(dir));
    target.join("dist").join(format!("apprentice{}", std::env::consts::EXE_SUFFIX))
}

/// The workspace root (the parent of this crate).
fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask lives in the workspace").to_owned()
}
