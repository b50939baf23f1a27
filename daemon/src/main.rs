//! `parcelgcs`: the ground-control daemon's command line. Thin: parses arguments, sets up tracing,
//! loads the config and hands over to the library crates.

mod analyze;
mod configure;
mod db;
mod demo;
mod logging;
mod logs;
mod parcel;
mod plan;
mod remote;
mod replay;
mod run;
mod sim;
mod tune;
mod wiring;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "parcelgcs",
    version,
    about = "Ground control for reconfigurable parcel drones"
)]
struct Cli {
    /// Log format on stderr: human-readable, or one JSON object per line.
    #[arg(long, value_enum, default_value_t = logging::LogFormat::Human, global = true)]
    log_format: logging::LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the daemon with the actors the config enables.
    Run {
        #[arg(long)]
        config: PathBuf,
    },
    /// Propose the module layout for a parcel and write every file the vehicle needs.
    Plan(plan::PlanArgs),
    /// Tune the roll and pitch rate controllers of one parcel by Ziegler–Nichols in simulation.
    Tune(tune::TuneArgs),
    /// Build or query the gains database.
    Db(db::DbArgs),
    /// Plan, gains, files and a verified parameter upload for a parcel, through the running
    /// daemon (`parcelgcs run` with a [control] section).
    Configure(configure::ConfigureArgs),
    /// Run the built-in simulated vehicle (a PX4 SITL stand-in) over MAVLink.
    Sim(sim::SimArgs),
    /// The paper's indoor experiment (Table 2) on the built-in simulator, end to end.
    Demo(demo::DemoArgs),
    /// RMSE of Table 2 flights against the setpoint (the paper's method), table, JSON, plots.
    Analyze(analyze::AnalyzeArgs),
    /// A recorded flight (its MCAP files) into Rerun: an .rrd file or a live viewer.
    Replay(replay::ReplayArgs),
    /// The vehicle's own flight logs over MAVLink's log protocol: list, download.
    Logs(logs::LogsArgs),
    /// A remote operator's client over Zenoh: list vehicles, watch telemetry, send commands.
    Remote(remote::RemoteArgs),
    /// Work with config files.
    Config {
        #[command(subcommand)]
        command: ConfigCommand,
    },
}

#[derive(Debug, Subcommand)]
enum ConfigCommand {
    /// Validate a config file and print it resolved, with every default filled in.
    Check { file: PathBuf },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Config {
            command: ConfigCommand::Check { file },
        } => config_check(&file),
        Command::Plan(args) => match plan::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("parcelgcs plan: {e:#}");
                ExitCode::from(2)
            }
        },
        Command::Logs(args) => match logs::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("parcelgcs logs: {e:#}");
                ExitCode::FAILURE
            }
        },
        Command::Demo(args) => match demo::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("parcelgcs demo: {e:#}");
                ExitCode::FAILURE
            }
        },
        Command::Replay(args) => match replay::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("parcelgcs replay: {e:#}");
                ExitCode::FAILURE
            }
        },
        Command::Analyze(args) => match analyze::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("parcelgcs analyze: {e:#}");
                ExitCode::from(2)
            }
        },
        Command::Tune(args) => match tune::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("parcelgcs tune: {e:#}");
                ExitCode::FAILURE
            }
        },
        Command::Configure(args) => match configure::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("parcelgcs configure: {e:#}");
                ExitCode::FAILURE
            }
        },
        Command::Db(args) => match db::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("parcelgcs db: {e:#}");
                ExitCode::FAILURE
            }
        },
        Command::Sim(args) => match sim::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("parcelgcs sim: {e:#}");
                ExitCode::FAILURE
            }
        },
        Command::Remote(args) => match remote::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("parcelgcs remote: {e:#}");
                ExitCode::FAILURE
            }
        },
        Command::Run { config } => {
            let layer = logging::init(cli.log_format);
            match run::run(&config, layer) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    tracing::error!("{e:#}");
                    eprintln!("parcelgcs: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

fn config_check(file: &std::path::Path) -> ExitCode {
    match parcelgcs_config::load(file) {
        Ok(cfg) => {
            print!("{}", cfg.to_toml_string());
            ExitCode::SUCCESS
        }
        Err(errors) => {
            eprintln!("{errors}");
            ExitCode::from(2)
        }
    }
}
