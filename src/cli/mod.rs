//! Command-line surface. One module per subcommand family.

mod bench;
mod chaos;
mod common;
mod config;
mod cut;
mod eval;
mod experiment;
mod fuzz;
mod progress;
mod report;
mod robot;
mod roles;
mod sim;
mod status;
mod simrobot;
mod train;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "navrl", version, about = "Distributed actor-learner training of gated-encoder DDPG navigation policies")]
struct Cli {
    /// Log filter (tracing's EnvFilter syntax), e.g. `info` or `navrl_learner=debug`.
    #[arg(long, global = true, env = "NAVRL_LOG", default_value = "info,zenoh=warn,zenoh_transport=warn,cdr_encoding=error")]
    log: String,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Trains in a local cluster inside one process (the embedded default).
    Train(train::TrainArgs),
    /// Runs the replay server alone (a Zenoh router on tcp/0.0.0.0:7447 by default).
    ReplayServer(roles::ReplayArgs),
    /// Runs the learner alone.
    Learner(roles::LearnerArgs),
    /// Runs one rollout worker.
    Worker(roles::WorkerArgs),
    /// Runs the on-robot inference worker (navrl's keys, or ROS 2 with --ros).
    Robot(robot::RobotArgs),
    /// Evaluates policies, DWA and the difficulty floor on identical episodes.
    Eval(eval::EvalArgs),
    /// Trains, evaluates and reports every row of the paper's tables over seeds.
    Experiment(experiment::ExperimentArgs),
    /// Benchmarks; the last line printed is one JSON object.
    Bench(bench::BenchArgs),
    /// Simulator tools: generate scenarios, render episodes, difficulty floors.
    Sim(sim::SimArgs),
    /// Probes of a running cluster (what its access control refuses), and fuzzing.
    Chaos(chaos::ChaosArgs),
    /// A live, read-only view of a running cluster (or one JSON snapshot).
    Status(status::StatusArgs),
    /// Makes a weights signing key (FILE, mode 0600) and its public half (FILE.pub).
    Keygen {
        /// Where the key goes; an existing key is read, not replaced.
        file: std::path::PathBuf,
    },
}

/// Keep the guard until exit: dropping it flushes the log.
pub fn init_tracing(filter: &str) -> tracing_appender::non_blocking::WorkerGuard {
    let filter = tracing_subscriber::EnvFilter::try_new(filter).unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let (writer, guard) = progress::log_writer();
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(writer).with_target(false).try_init();
    guard
}

fn keygen(file: &std::path::Path) -> anyhow::Result<()> {
    let k = navrl_proto::auth::signing_key(file)?;
    println!("{}", navrl_proto::auth::hex(k.verifying_key().as_bytes()));
    eprintln!("signing key {} (keep it on the learner), public key {} (for workers and robots)", file.display(), navrl_proto::auth::public_path(file).display());
    Ok(())
}

/// A panic in any thread ends the process with exit code 101 and a log line naming
/// the thread and the place: a role that lost a thread is not a role to keep running,
/// and its supervisor (compose, systemd, `navrl train`'s caller) must see it.
fn panics_are_failures() {
    std::panic::set_hook(Box::new(|info| {
        let thread = std::thread::current().name().unwrap_or("unnamed").to_string();
        let what = info.payload().downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| info.payload().downcast_ref::<String>().cloned()).unwrap_or_else(|| "a panic".into());
        let at = info.location().map(|l| format!("{}:{}", l.file(), l.line())).unwrap_or_default();
        tracing::error!("thread `{thread}` panicked at {at}: {what}; navrl exits");
        eprintln!("navrl: thread `{thread}` panicked at {at}: {what}");
        std::process::exit(101);
    }));
}

pub fn run() -> ExitCode {
    let cli = Cli::parse();
    // Anchors the process start that every role's stats report.
    let _ = navrl_proto::Presence::of_process();
    let log = init_tracing(&cli.log);
    panics_are_failures();
    let res = match cli.cmd {
        Cmd::Train(a) => train::run(a),
        Cmd::ReplayServer(a) => roles::replay(a),
        Cmd::Learner(a) => roles::learner(a),
        Cmd::Worker(a) => roles::worker(a),
        Cmd::Robot(a) => robot::run(a),
        Cmd::Eval(a) => eval::run(a),
        Cmd::Experiment(a) => experiment::run(a),
        Cmd::Bench(a) => bench::run(a),
        Cmd::Sim(a) => sim::run(a),
        Cmd::Keygen { file } => keygen(&file),
        Cmd::Chaos(a) => chaos::run(a),
        Cmd::Status(a) => status::run(a),
    };
    // The log's last lines before the error that ends it.
    drop(log);
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("navrl: error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::FAILURE
        }
    }
}
