//! `planner gen`: write generated scenarios in FORMAT.md.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};
use planner::generate::survey::StationLayout;
use planner::generate::{RandomParams, SurveyParams, random, survey};
use planner::mission::wpl::write_wpl;
use planner::scenario::{ScenarioFile, to_toml};

use crate::Outcome;

#[derive(Debug, Subcommand)]
pub enum GenCommand {
    /// The paper's random ellipse missions (local frame, inline waypoints).
    Random(RandomArgs),
    /// Lawn-mower survey missions over rectangles (geodetic, .waypoints files beside the scenario).
    Survey(SurveyArgs),
    /// The deployment file (bridge and live planner) that flies a scenario's fleet.
    Deployment(DeploymentArgs),
}

#[derive(Debug, Args)]
pub struct DeploymentArgs {
    /// Geodetic scenario (default: the built-in survey).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// UDP port the bridge binds for the first vehicle (`udpin`; PX4 SITL's
    /// API link sends to 14540 + instance).
    #[arg(long, default_value_t = 14540)]
    vehicle_port: u16,
    /// UDP port of the first station.
    #[arg(long, default_value_t = 14600)]
    station_port: u16,
    /// Deployment file to write.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Debug, Args)]
pub struct RandomArgs {
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, default_value_t = 6)]
    uavs: usize,
    /// Waypoints per mission.
    #[arg(long, default_value_t = 50)]
    waypoints: usize,
    #[arg(long, default_value_t = 5)]
    stations: usize,
    /// Charged batteries per station.
    #[arg(long, default_value_t = 10)]
    batteries: u32,
    /// Scenario file to write.
    #[arg(short, long)]
    output: PathBuf,
}

/// `--layout` of `gen survey`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum LayoutArg {
    Outline,
    Between,
}

#[derive(Debug, Args)]
pub struct SurveyArgs {
    /// Survey parameters (TOML, the fields of config/survey.toml); flags override them.
    #[arg(long)]
    params: Option<PathBuf>,
    #[arg(long)]
    uavs: Option<usize>,
    #[arg(long)]
    stations: Option<usize>,
    /// Rectangle width (east-west), metres.
    #[arg(long)]
    width_m: Option<f64>,
    /// Rectangle height (north-south), metres.
    #[arg(long)]
    height_m: Option<f64>,
    /// Transect spacing, metres.
    #[arg(long)]
    spacing_m: Option<f64>,
    /// Flight time on one battery, seconds.
    #[arg(long)]
    max_flight_time_s: Option<f64>,
    /// Charged batteries per station.
    #[arg(long)]
    batteries: Option<u32>,
    /// Where the stations stand: around the block (`outline`) or between
    /// the rectangles, one per two UAVs at most (`between`: large fleets).
    #[arg(long, value_enum)]
    layout: Option<LayoutArg>,
    /// A waypoint every this many metres along each transect (default:
    /// only the transects' ends).
    #[arg(long)]
    waypoint_every_m: Option<f64>,
    /// Scenario file to write; missions go beside it as STEM-uavN.waypoints.
    #[arg(short, long)]
    output: PathBuf,
}

pub fn run(cmd: GenCommand) -> anyhow::Result<Outcome> {
    match cmd {
        GenCommand::Random(a) => {
            let p = RandomParams {
                seed: a.seed,
                uavs: a.uavs,
                waypoints: a.waypoints,
                stations: a.stations,
                batteries: a.batteries,
                ..RandomParams::default()
            };
            let file = random(&p).map_err(anyhow::Error::msg)?;
            write_scenario(&a.output, &file)?;
        }
        GenCommand::Survey(a) => {
            let mut p: SurveyParams = match &a.params {
                Some(path) => {
                    let text = std::fs::read_to_string(path)
                        .with_context(|| format!("{}: cannot read", path.display()))?;
                    toml::from_str(&text)
                        .with_context(|| format!("{}: not survey parameters", path.display()))?
                }
                None => toml::from_str(planner::generate::BUILTIN_SURVEY_TOML)?,
            };
            p.uavs = a.uavs.unwrap_or(p.uavs);
            p.stations = a.stations.unwrap_or(p.stations);
            p.width_m = a.width_m.unwrap_or(p.width_m);
            p.height_m = a.height_m.unwrap_or(p.height_m);
            p.spacing_m = a.spacing_m.unwrap_or(p.spacing_m);
            p.max_flight_time_s = a.max_flight_time_s.unwrap_or(p.max_flight_time_s);
            p.batteries = a.batteries.unwrap_or(p.batteries);
            if let Some(layout) = a.layout {
                p.station_layout = match layout {
                    LayoutArg::Outline => StationLayout::Outline,
                    LayoutArg::Between => StationLayout::Between,
                };
            }
            p.waypoint_every_m = a.waypoint_every_m.or(p.waypoint_every_m);
            p.name = stem(&a.output);
            let g = survey(&p).map_err(anyhow::Error::msg)?;
            let dir = a.output.parent().unwrap_or(Path::new("."));
            for (name, items) in &g.missions {
                let path = dir.join(name);
                std::fs::write(&path, write_wpl(items))
                    .with_context(|| format!("{}: cannot write", path.display()))?;
            }
            write_scenario(&a.output, &g.scenario)?;
        }
        GenCommand::Deployment(a) => {
            let scn = match &a.scenario {
                Some(p) => planner::scenario::load(p)?,
                None => planner::generate::builtin_survey()?,
            };
            let d = planner::live::Deployment::for_scenario(&scn, a.vehicle_port, a.station_port)
                .context("a deployment needs a geodetic scenario (frame = \"geodetic\")")?;
            // Never write a file the bridge and `planner run` would refuse.
            if let Err(problems) = d.validate() {
                let lines: Vec<String> = problems.iter().map(ToString::to_string).collect();
                anyhow::bail!(
                    "{}: the generated deployment is invalid:\n{}",
                    a.output.display(),
                    lines.join("\n")
                );
            }
            let text = format!(
                "# Deployment of {}: written by `planner gen deployment`; read by the bridge\n\
                 # and by `planner run`.\n\
                 # [bridge] state_dir: where the bridge keeps its execution state across\n\
                 # restarts (bridge-state.json); relative to this file's directory.\n\
                 # [bridge.plausibility]: the limits within which the bridge believes\n\
                 # telemetry (README \"Plausibility\"); tune them for the site.\n{}",
                d.name,
                toml::to_string(&d)?
            );
            std::fs::write(&a.output, text)
                .with_context(|| format!("{}: cannot write", a.output.display()))?;
        }
    }
    Ok(Outcome::Done)
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "survey".into())
}

fn write_scenario(path: &Path, file: &ScenarioFile) -> anyhow::Result<()> {
    std::fs::write(path, to_toml(file))
        .with_context(|| format!("{}: cannot write", path.display()))?;
    tracing::info!(path = %path.display(), "scenario written");
    Ok(())
}
