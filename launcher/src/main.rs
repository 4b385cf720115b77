//! `xcav`: the launcher and every service of the stack in one executable.
//!
//! `xcav run [STACK]` starts a stack (its embedded default: leveling in power mode with online
//! learning, realtime, shipped models), `xcav collect` records golden-sample excitation data,
//! `xcav train` fits the three cylinder models, `xcav report` summarises a recording. The service
//! subcommands (`plant-sim`, `planner`, `controller`, `learner`, `exciter`, `recorder`) are what
//! the launcher spawns; a stack file may name any other executable instead.

mod conformance;
#[cfg(test)]
mod decoded_fuzz;
mod embedded;
mod evaluate;
mod inverse;
mod latency;
mod process_tree;
mod report;
mod supervisor;
mod tools;
mod train;
mod watchdog;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "xcav",
    version,
    about = "Learned, self-calibrating cylinder-velocity control for excavators"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a stack (default: the embedded leveling stack).
    Run(supervisor::RunArgs),
    /// Golden-sample excitation run in normal mode → MCAP.
    Collect(supervisor::CollectArgs),
    /// Fit the three cylinder models from recordings (paper Table 1 settings).
    Train(train::TrainArgs),
    /// The paper's experiment: normal/power mode × fixed/learning, speed tracking and height error.
    Evaluate(evaluate::EvaluateArgs),
    /// Summarise a recording: ticks, late commands, weights, latency, speed tracking, height
    /// error.
    Report {
        /// The MCAP recording.
        recording: PathBuf,
    },
    /// Per-hop latency of a recording: a table, JSON, and a PNG of the distributions.
    Latency(latency::LatencyArgs),
    /// Finish the recording a killed recorder left as `FILE.part`: keep every complete chunk,
    /// end the file there and install it as FILE (a recording already at FILE is kept as
    /// FILE's `<stem>.<n>.<ext>`).
    Recover {
        /// The recording (`x.mcap` or `x.mcap.part`).
        recording: PathBuf,
    },
    /// The hardware conformance kit: run the stack on a plant command and check the contract.
    Conformance(conformance::ConformanceArgs),
    /// The kit's probe (started by `xcav conformance`).
    #[command(hide = true)]
    ConformanceProbe(conformance::ProbeArgs),
    /// The domains (stacks) on this machine, with their services and live nodes.
    Domains(tools::DomainsArgs),
    /// The services of a running stack: type, size, publishers, subscribers.
    Topics(tools::TopicsArgs),
    /// Print a topic of a running stack as JSON lines.
    Echo(tools::EchoArgs),
    /// Measure the publish rate of a topic of a running stack.
    Hz(tools::HzArgs),
    /// The launcher's warden (started by every launch): stops the stack's process groups if the
    /// launcher dies.
    #[command(hide = true)]
    Warden(process_tree::WardenArgs),
    /// Service: the simulated plant.
    PlantSim(xcav_plant_sim::PlantArgs),
    /// Service: TCP planner + inverse kinematics.
    Planner(xcav_planner::PlannerArgs),
    /// Service: one cylinder controller.
    Controller(xcav_controller::ControllerArgs),
    /// Service: the online learner.
    Learner(xcav_learner::LearnerArgs),
    /// Service: excitation for data collection.
    Exciter(xcav_exciter::ExciterArgs),
    /// Service: record every topic to MCAP.
    Recorder(xcav_recorder::RecorderArgs),
    /// Service: serve every topic to Foxglove over WebSocket (`xcav run --foxglove`).
    FoxgloveBridge(xcav_foxglove::BridgeArgs),
    /// Benchmarks: `xcav bench ipc` measures IPC latency between two processes.
    #[command(subcommand)]
    Bench(xcav_bench::BenchCmd),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let role = match &cli.cmd {
        Cmd::PlantSim(_) => "plant",
        Cmd::Planner(_) => "planner",
        Cmd::Controller(_) => "controller",
        Cmd::Learner(_) => "learner",
        Cmd::Exciter(_) => "exciter",
        Cmd::Recorder(_) => "recorder",
        Cmd::FoxgloveBridge(_) => "foxglove",
        Cmd::ConformanceProbe(_) => "probe",
        _ => "xcav",
    };
    xcav_runtime::init_logging(role);
    let result: Result<ExitCode> = match cli.cmd {
        Cmd::Run(a) => supervisor::run(a),
        Cmd::Collect(a) => supervisor::collect(a),
        Cmd::Train(a) => train::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Evaluate(a) => evaluate::run(a),
        Cmd::Report { recording } => report::print(&recording).map(|_| ExitCode::SUCCESS),
        Cmd::Latency(a) => latency::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Recover { recording } => xcav_recorder::recover(&recording)
            .map(|r| {
                println!("{r}");
                ExitCode::SUCCESS
            })
            .map_err(Into::into),
        Cmd::Conformance(a) => conformance::run(a),
        Cmd::Warden(a) => process_tree::run_warden(a).map(|_| ExitCode::SUCCESS),
        Cmd::ConformanceProbe(a) => conformance::run_probe(a).map(|_| ExitCode::SUCCESS),
        Cmd::Domains(a) => tools::domains(a).map(|_| ExitCode::SUCCESS),
        Cmd::Topics(a) => tools::topics(a).map(|_| ExitCode::SUCCESS),
        Cmd::Echo(a) => tools::echo(a).map(|_| ExitCode::SUCCESS),
        Cmd::Hz(a) => tools::hz(a).map(|_| ExitCode::SUCCESS),
        Cmd::PlantSim(a) => xcav_plant_sim::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Planner(a) => xcav_planner::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Controller(a) => xcav_controller::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Learner(a) => xcav_learner::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Exciter(a) => xcav_exciter::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Recorder(a) => xcav_recorder::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::FoxgloveBridge(a) => xcav_foxglove::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Bench(c) => c.run().map(|_| ExitCode::SUCCESS),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            let who = if role == "xcav" {
                "xcav".to_string()
            } else {
                format!("xcav {role}")
            };
            eprintln!("{who}: error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes, `: `-separated, leaving out a cause whose text the message before
/// it already quotes (library errors often print their source inline).
pub(crate) fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
}
