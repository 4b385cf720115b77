//! `xcav`: the launcher and every service of the stack in one executable.
//!
//! `xcav run [STACK]` starts a stack (its embedded default: leveling in power mode with online
//! learning, realtime, shipped models), `xcav collect [STACK]` records golden-sample excitation
//! data, `xcav check [STACK]` validates a stack and prints it resolved, `xcav conformance
//! [STACK]` checks a plant against the contract, `xcav train` fits the three cylinder models,
//! `xcav report` summarises a recording; `-v` / `-q` set the log level of the launcher and the
//! processes it starts, `xcav completions SHELL` prints a completion script. The service
//! subcommands (`plant-sim`, `planner`, `controller`, `learner`, `exciter`, `recorder`,
//! `foxglove-bridge`) are what the launcher spawns from a stack's `[[process]]` commands, hidden
//! from `--help` with the launcher's helpers (`warden`, `conformance-probe`); a stack file may
//! name any other executable instead.

mod check;
mod conformance;
#[cfg(test)]
mod decoded_fuzz;
mod embedded;
mod evaluate;
mod inverse;
mod latency;
mod operator;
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
    about = "Learned, self-calibrating cylinder-velocity control for excavators",
    after_help = "Hidden: the services a stack's [[process]] commands start (plant-sim, planner,\n\
                  controller, learner, exciter, recorder, foxglove-bridge) and the launcher's\n\
                  helpers conformance-probe and warden; `xcav <name> --help` shows each."
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    #[command(flatten)]
    verbosity: xcav_cli::Verbosity,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a stack (default: the embedded leveling stack).
    Run(supervisor::RunArgs),
    /// Record golden-sample excitation data (default: the embedded collection stack).
    ///
    /// A run in normal mode whose exciter moves every cylinder; the recording is what `xcav
    /// train` fits the models from.
    Collect(supervisor::CollectArgs),
    /// Validate a stack as `xcav run` would; print it resolved (every default) as TOML.
    Check(check::CheckArgs),
    /// Write the embedded defaults (stacks, machines, models) into a folder to edit.
    Init {
        /// The folder (created; files already in it are never overwritten).
        dir: PathBuf,
    },
    /// Fit the three cylinder models from recordings (paper Table 1 settings).
    Train(train::TrainArgs),
    /// The paper's experiment on six machines: accuracy, tracking, height error, targets.
    Evaluate(evaluate::EvaluateArgs),
    /// Summarise a recording: ticks, late commands, weights, latency, tracking, height.
    Report(report::ReportArgs),
    /// Per-hop latency of a recording: a table, JSON, and a PNG of the distributions.
    Latency(latency::LatencyArgs),
    /// Finish the recording a killed recorder left as `FILE.part`.
    ///
    /// Keeps every complete chunk, ends the file there and installs it as FILE (a recording
    /// already at FILE is kept as FILE's `<stem>.<n>.<ext>`).
    Recover {
        /// The recording (`x.mcap` or `x.mcap.part`).
        recording: PathBuf,
    },
    /// The hardware conformance kit: run a stack on a plant and check the contract.
    Conformance(conformance::ConformanceArgs),
    /// The kit's probe (started by `xcav conformance`).
    #[command(hide = true)]
    ConformanceProbe(conformance::ProbeArgs),
    /// The domains (stacks) on this machine: their services and live nodes.
    Domains(tools::DomainsArgs),
    /// The services of a running stack: type, size, publishers, subscribers.
    Topics(tools::TopicsArgs),
    /// Print a topic of a running stack as JSON lines.
    Echo(tools::EchoArgs),
    /// Measure the publish rate of a topic of a running stack.
    Hz(tools::HzArgs),
    /// The operator's enable (a dead-man, held while it runs) or emergency stop.
    ///
    /// For a stack with an `[operator]` section (every external plant's).
    Operator(operator::OperatorArgs),
    /// The launcher's warden (started by every launch): stops the stack's process groups if the
    /// launcher dies.
    #[command(hide = true)]
    Warden(process_tree::WardenArgs),
    /// Service: the simulated plant.
    #[command(hide = true)]
    PlantSim(xcav_plant_sim::PlantArgs),
    /// Service: TCP planner + inverse kinematics.
    #[command(hide = true)]
    Planner(xcav_planner::PlannerArgs),
    /// Service: one cylinder controller.
    #[command(hide = true)]
    Controller(xcav_controller::ControllerArgs),
    /// Service: the online learner.
    #[command(hide = true)]
    Learner(xcav_learner::LearnerArgs),
    /// Service: excitation for data collection.
    #[command(hide = true)]
    Exciter(xcav_exciter::ExciterArgs),
    /// Service: record every topic to MCAP.
    #[command(hide = true)]
    Recorder(xcav_recorder::RecorderArgs),
    /// Service: serve every topic to Foxglove over WebSocket (`xcav run --foxglove`).
    #[command(hide = true)]
    FoxgloveBridge(xcav_foxglove::BridgeArgs),
    /// Benchmarks: IPC latency between two processes, the timer's wake-up.
    #[command(subcommand)]
    Bench(xcav_bench::BenchCmd),
    /// Print a shell completion script.
    ///
    /// For bash: `xcav completions bash > ~/.local/share/bash-completion/completions/xcav`.
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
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
    let filter = cli.verbosity.filter();
    if let Some(f) = filter {
        // Before any thread exists: the processes a launcher starts inherit the level.
        std::env::set_var("RUST_LOG", f);
    }
    xcav_cli::init_logging(role, filter);
    let quiet = cli.verbosity.is_quiet();
    let result: Result<ExitCode> = match cli.cmd {
        Cmd::Run(mut a) => {
            a.common.quiet = quiet;
            supervisor::run(a)
        }
        Cmd::Collect(mut a) => {
            a.common.quiet = quiet;
            supervisor::collect(a)
        }
        Cmd::Check(a) => check::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Init { dir } => embedded::write_defaults(&dir).map(|files| {
            for f in &files {
                println!("{}", f.display());
            }
            eprintln!(
                "xcav init: wrote the defaults; run them with `xcav run {}`",
                dir.join("configs/leveling.toml").display()
            );
            ExitCode::SUCCESS
        }),
        Cmd::Train(a) => train::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Evaluate(a) => evaluate::run(a),
        Cmd::Report(a) => report::print(&a).map(|_| ExitCode::SUCCESS),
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
        Cmd::Operator(a) => operator::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::PlantSim(a) => xcav_plant_sim::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Planner(a) => xcav_planner::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Controller(a) => xcav_controller::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Learner(a) => xcav_learner::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Exciter(a) => xcav_exciter::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Recorder(a) => xcav_recorder::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::FoxgloveBridge(a) => xcav_foxglove::run(a).map(|_| ExitCode::SUCCESS),
        Cmd::Bench(c) => c.run().map(|_| ExitCode::SUCCESS),
        Cmd::Completions { shell } => {
            clap_complete::generate(
                shell,
                &mut <Cli as clap::CommandFactory>::command(),
                "xcav",
                &mut std::io::stdout(),
            );
            Ok(ExitCode::SUCCESS)
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
        Cli::try_parse_from(std::iter::once("xcav").chain(args.iter().copied()))
    }

    #[test]
    fn foxglove_takes_its_address_only_after_an_equals_sign() {
        let Cmd::Run(a) = parse(&["run", "--foxglove", "my.toml"]).unwrap().cmd else {
            panic!("not run");
        };
        assert_eq!(a.stack.as_deref(), Some(std::path::Path::new("my.toml")));
        assert_eq!(a.common.foxglove.as_deref(), Some("127.0.0.1:8765"));
        let Cmd::Run(a) = parse(&["run", "--foxglove=0.0.0.0:9000"]).unwrap().cmd else {
            panic!("not run");
        };
        assert_eq!(a.stack, None);
        assert_eq!(a.common.foxglove.as_deref(), Some("0.0.0.0:9000"));
    }

    /// One grammar: wherever `--json` exists it is a flag (JSON on stdout instead of the
    /// table), never a path.
    #[test]
    fn every_json_option_is_a_flag() {
        fn walk(cmd: &clap::Command, path: &str, found: &mut Vec<String>) {
            for a in cmd.get_arguments() {
                if a.get_long() == Some("json") {
                    assert!(
                        matches!(a.get_action(), clap::ArgAction::SetTrue),
                        "`{path} --json` takes a value"
                    );
                    found.push(path.to_string());
                }
            }
            for sub in cmd.get_subcommands() {
                walk(sub, &format!("{path} {}", sub.get_name()), found);
            }
        }
        let mut found = Vec::new();
        walk(&Cli::command(), "xcav", &mut found);
        for expected in [
            "xcav domains",
            "xcav topics",
            "xcav report",
            "xcav latency",
            "xcav conformance",
            "xcav bench ipc",
            "xcav bench timer",
        ] {
            assert!(found.iter().any(|f| f == expected), "{expected}: {found:?}");
        }
    }

    #[test]
    fn collect_takes_its_stack_as_run_does() {
        let Cmd::Collect(a) = parse(&["collect", "my.toml", "--quiet"]).unwrap().cmd else {
            panic!("not collect");
        };
        assert_eq!(a.stack.as_deref(), Some(std::path::Path::new("my.toml")));
        assert!(parse(&["collect", "--stack", "my.toml"]).is_err());
    }

    /// One grammar for the stack: positional wherever a subcommand runs one.
    #[test]
    fn conformance_takes_its_stack_as_run_does() {
        let Cmd::Conformance(a) = parse(&["conformance", "my.toml", "--", "plant", "--x"])
            .unwrap()
            .cmd
        else {
            panic!("not conformance");
        };
        assert_eq!(a.stack.as_deref(), Some(std::path::Path::new("my.toml")));
        assert_eq!(a.plant, ["plant", "--x"]);
        let Cmd::Conformance(a) = parse(&["conformance", "--", "plant"]).unwrap().cmd else {
            panic!("not conformance");
        };
        assert_eq!(a.stack, None);
        assert!(parse(&["conformance", "--stack", "my.toml"]).is_err());
        for sub in ["run", "collect", "check", "conformance"] {
            let cmd = Cli::command();
            let sub = cmd.find_subcommand(sub).unwrap();
            let stack = sub
                .get_arguments()
                .find(|a| a.get_id() == "stack")
                .unwrap_or_else(|| panic!("{} has no stack", sub.get_name()));
            assert!(stack.is_positional(), "{}: --stack", sub.get_name());
        }
    }

    /// Closed sets are value enums: a typo is refused naming the choices.
    #[test]
    fn closed_sets_refuse_a_typo_with_the_choices() {
        for (args, choices) in [
            (&["run", "--clock", "lockstp"][..], "realtime, lockstep"),
            (
                &["run", "--wait", "spinn"][..],
                "block, spin, spin-yield, deadline, after",
            ),
            (
                &["conformance", "--clock", "al"][..],
                "both, lockstep, realtime",
            ),
            (
                &["train", "x.mcap", "--direction-split", "boom,stik"][..],
                "boom, arm, bucket",
            ),
            (&["completions", "tcsh"][..], "bash"),
        ] {
            let e = parse(args).err().expect("refused");
            assert_eq!(e.kind(), clap::error::ErrorKind::InvalidValue, "{args:?}");
            assert!(e.to_string().contains(choices), "{args:?}: {e}");
        }
        let Cmd::Run(a) = parse(&["run", "--wait", "deadline", "--clock", "lockstep"])
            .unwrap()
            .cmd
        else {
            panic!("not run");
        };
        assert_eq!(a.common.clock, Some(supervisor::ClockArg::Lockstep));
        assert_eq!(
            a.common.wait.map(|w| w.strategy().code()),
            Some(shm_types::WAIT_DEADLINE)
        );
    }

    /// `-v` / `-q` anywhere on the line; `-q` also drops the run summary.
    #[test]
    fn verbosity_is_global() {
        let cli = parse(&["run", "my.toml", "-vv"]).unwrap();
        assert_eq!(cli.verbosity.filter(), Some("trace"));
        let cli = parse(&["-q", "collect"]).unwrap();
        assert!(cli.verbosity.is_quiet());
        assert_eq!(cli.verbosity.filter(), Some("warn"));
        assert_eq!(
            parse(&["report", "r.mcap"]).unwrap().verbosity.filter(),
            None
        );
    }

    #[test]
    fn completions_name_every_visible_subcommand() {
        let mut out = Vec::new();
        clap_complete::generate(
            clap_complete::Shell::Bash,
            &mut Cli::command(),
            "xcav",
            &mut out,
        );
        let script = String::from_utf8(out).unwrap();
        for sub in ["run", "conformance", "evaluate", "completions"] {
            assert!(script.contains(sub), "{sub}");
        }
        assert!(script.contains("--profile"), "options too");
    }

    #[test]
    fn a_cylinder_typo_is_refused_with_the_choices() {
        let e = parse(&[
            "controller",
            "--stack",
            "s.toml",
            "--domain",
            "d",
            "--cylinder",
            "bom",
        ])
        .err()
        .expect("refused");
        assert_eq!(e.kind(), clap::error::ErrorKind::InvalidValue);
        let text = e.to_string();
        assert!(
            text.contains("bom") && text.contains("boom, arm, bucket"),
            "{text}"
        );
    }

    #[test]
    fn the_services_are_hidden_from_the_help_but_still_parse() {
        let help = Cli::command().render_help().to_string();
        let commands = help
            .split("Commands:")
            .nth(1)
            .and_then(|c| c.split("Options:").next())
            .expect("a command list");
        let listed: Vec<&str> = commands
            .lines()
            .filter_map(|l| l.split_whitespace().next())
            .collect();
        for hidden in [
            "plant-sim",
            "planner",
            "controller",
            "learner",
            "exciter",
            "recorder",
            "foxglove-bridge",
            "conformance-probe",
            "warden",
        ] {
            assert!(!listed.contains(&hidden), "{hidden} listed:\n{help}");
            assert!(
                help.contains(hidden),
                "{hidden} named by the after-help:\n{help}"
            );
            assert!(Cli::command().find_subcommand(hidden).is_some());
        }
        for shown in [
            "run",
            "collect",
            "check",
            "train",
            "evaluate",
            "conformance",
            "completions",
        ] {
            assert!(listed.contains(&shown), "{shown} missing:\n{help}");
        }
    }
}
