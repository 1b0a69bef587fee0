//! `planner`: plan battery swaps offline, generate scenarios, benchmark.
//!
//! Exit codes: 0 a plan (optimal or feasible), 1 infeasible or unsolved,
//! 2 bad input or usage.

mod bench;
mod bench_ipc;
mod bench_nodes;
mod bench_replan;
mod check_config_cmd;
mod demo_cmd;
mod generate_cmd;
mod plan_cmd;
mod run_cmd;
mod watch_cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Battery-swap planner for UAV fleets on Droneport stations.
#[derive(Debug, Parser)]
#[command(name = "planner", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Plan the swaps of a scenario (FORMAT.md); without SCENARIO, the built-in survey.
    Plan(plan_cmd::PlanArgs),
    /// Generate a scenario file.
    #[command(subcommand)]
    Gen(generate_cmd::GenCommand),
    /// Solve the benchmark suite and print its table.
    Bench(bench::BenchArgs),
    /// Benchmark the IPC contract across processes: latency, fan-in, state change to plan.
    BenchIpc(bench_ipc::BenchIpcArgs),
    /// A publisher process of `bench-ipc` (started by it).
    #[command(hide = true)]
    BenchIpcPeer(bench_ipc::PeerArgs),
    /// The live planner process: plan from the bridge's iceoryx2 services, publish plans.
    Run(run_cmd::RunArgs),
    /// Check a deployment file: every problem at once, nothing started.
    CheckConfig(check_config_cmd::CheckConfigArgs),
    /// Subscribe to every service and print what goes by, once a second.
    Watch(watch_cmd::WatchArgs),
    /// Fly a survey end to end: simulator, bridge and planner as processes, with live progress.
    Demo(demo_cmd::DemoArgs),
}

/// How a command ended, as the exit code says it.
pub enum Outcome {
    /// A plan was found (optimal or feasible), or the command did its job.
    Done,
    /// No plan: infeasible or unsolved.
    NoPlan,
}

fn main() -> ExitCode {
    // A closed pipe (`planner plan | head`) ends the process quietly, as
    // with any Unix tool, instead of a panic in `print!`.
    // SAFETY: restoring the default disposition of SIGPIPE at start-up,
    // before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        // Colours only for a person at a terminal, not in logs and pipes.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Plan(a) => plan_cmd::run(a),
        Command::Gen(g) => generate_cmd::run(g),
        Command::Bench(b) => bench::run(b),
        Command::BenchIpc(b) => bench_ipc::run(b),
        Command::BenchIpcPeer(p) => bench_ipc::run_peer(p),
        Command::Run(r) => run_cmd::run(r),
        Command::CheckConfig(c) => check_config_cmd::run(c),
        Command::Watch(w) => watch_cmd::run(w),
        Command::Demo(d) => demo_cmd::run(d),
    };
    match result {
        Ok(Outcome::Done) => ExitCode::SUCCESS,
        Ok(Outcome::NoPlan) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
