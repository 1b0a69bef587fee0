//! `planner check-config`: validate a deployment file without starting
//! anything, so a site's file can be checked before a flight (and in CI).

use std::path::PathBuf;

use clap::Args;
use planner::live::Deployment;

use crate::Outcome;

#[derive(Debug, Args)]
pub struct CheckConfigArgs {
    /// Deployment file to check (as read by the bridge and `planner run`).
    file: PathBuf,
}

/// Prints `FILE: ok (N vehicles, M stations)`; any problem is an error
/// (exit 2) listing every problem, one a line, as the bridge and
/// `planner run` would refuse the file with.
pub fn run(a: CheckConfigArgs) -> anyhow::Result<Outcome> {
    let d = Deployment::load(&a.file)?;
    println!(
        "{}: ok ({} vehicles, {} stations)",
        a.file.display(),
        d.vehicles.len(),
        d.stations.len()
    );
    Ok(Outcome::Done)
}
