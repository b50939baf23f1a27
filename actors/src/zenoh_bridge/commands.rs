//! The operator's commands: their names in the key space, what each becomes (a MAVLink
//! COMMAND_LONG through the vehicle link, a mission start, the offboard experiment's start or
//! abort), and the JSON reply a query gets.
//!
//! The mapping is pure and tested without Zenoh; [`execute`] carries a command out over the
//! daemon's handles and returns the reply's JSON, which is the vehicle's own outcome (the
//! COMMAND_ACK result as the vehicle link reports it, or the pre-flight report of an experiment
//! start), never a made-up "ok".

use parcelgcs_protocols::mav::common::MavCmd;
use parcelgcs_protocols::mav::px4_mode::Px4Mode;
use serde::Serialize;

use crate::mission::MissionClient;
use crate::mission::logic::MissionError;
use crate::offboard::OffboardHandle;
use crate::vehicle::VehicleHandle;
use crate::vehicle::logic::CommandRequest;

/// A command an operator may send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Arm,
    Disarm,
    Takeoff,
    Hold,
    Land,
    Rtl,
    Abort,
    StartMission,
    StartExperiment,
}

impl Command {
    pub const ALL: [Command; 9] = [
        Command::Arm,
        Command::Disarm,
        Command::Takeoff,
        Command::Hold,
        Command::Land,
        Command::Rtl,
        Command::Abort,
        Command::StartMission,
        Command::StartExperiment,
    ];

    /// The command's last key chunk.
    pub fn name(self) -> &'static str {
        match self {
            Command::Arm => "arm",
            Command::Disarm => "disarm",
            Command::Takeoff => "takeoff",
            Command::Hold => "hold",
            Command::Land => "land",
            Command::Rtl => "rtl",
            Command::Abort => "abort",
            Command::StartMission => "start_mission",
            Command::StartExperiment => "start_experiment",
        }
    }

    pub fn parse(name: &str) -> Option<Command> {
        Command::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The COMMAND_LONG a direct vehicle command is; None for the commands that go through an
    /// actor (abort, start_mission, start_experiment).
    ///
    /// Take-off leaves param7 (altitude) NaN so PX4 climbs to MIS_TAKEOFF_ALT; hold is
    /// AUTO.LOITER, PX4's "Hold" mode.
    pub fn vehicle_request(self, requested_by: &str) -> Option<CommandRequest> {
        let nan = f32::NAN;
        let (command, params) = match self {
            Command::Arm => (
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ),
            Command::Disarm => (
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ),
            Command::Takeoff => (
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                [nan, 0.0, 0.0, nan, nan, nan, nan],
            ),
            Command::Hold => {
                let (p1, p2, p3) = Px4Mode::AutoLoiter.do_set_mode_params();
                (
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [p1, p2, p3, 0.0, 0.0, 0.0, 0.0],
                )
            }
            Command::Land => (
                MavCmd::MAV_CMD_NAV_LAND,
                [0.0, 0.0, 0.0, nan, nan, nan, nan],
            ),
            Command::Rtl => (MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7]),
            Command::Abort | Command::StartMission | Command::StartExperiment => return None,
        };
        Some(CommandRequest {
            command,
            params,
            requested_by: requested_by.to_owned(),
        })
    }
}

/// What a command query is answered with (JSON, schema `parcelgcs.CommandReply`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CommandReply {
    /// The command's name (`arm`, `start_experiment`, ...).
    pub command: String,
    /// "accepted" or the vehicle's refusal ("denied", "failed", "temporarily_rejected",
    /// "unsupported", "timeout", "link_down"); for start_experiment "accepted" when the
    /// pre-flight check passed, "denied" when it did not; for abort "requested".
    pub result: String,
    /// MAVLink command number, for the commands that are one COMMAND_LONG.
    pub mav_cmd: Option<u16>,
    /// Attempts the vehicle link made.
    pub attempts: Option<u32>,
    pub detail: String,
    /// The pre-flight report of an experiment start.
    pub preflight: Option<crate::bus::PreflightReport>,
}

impl CommandReply {
    pub const SCHEMA: &'static str = "parcelgcs.CommandReply";
}

/// Why a command could not be carried out at all (answered with a Zenoh error reply).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    #[error("unknown command `{name}`; known are {known}")]
    Unknown { name: String, known: String },
    #[error("`{command}` needs {needs}, which this daemon does not run")]
    NotAvailable {
        command: &'static str,
        needs: &'static str,
    },
    #[error("`{command}`: {detail}")]
    Failed {
        command: &'static str,
        detail: String,
    },
}

/// The daemon's ways in that commands go through; any may be absent.
#[derive(Debug, Clone, Default)]
pub struct CommandTargets {
    pub vehicle: Option<VehicleHandle>,
    pub mission: Option<MissionClient>,
    pub offboard: Option<OffboardHandle>,
    /// The configurator, for the `config/*` queryables.
    pub configurator: Option<crate::configurator::ConfiguratorHandle>,
}

/// The list of known command names, for error messages.
pub fn known_commands() -> String {
    Command::ALL.map(Command::name).join(", ")
}

/// Carries out `name` and returns the reply.
pub async fn execute(
    targets: &CommandTargets,
    name: &str,
    requested_by: &str,
) -> Result<CommandReply, CommandError> {
    let command = Command::parse(name).ok_or_else(|| CommandError::Unknown {
        name: name.to_owned(),
        known: known_commands(),
    })?;
    let cname = command.name();
    let reply = |result: &str, detail: String| CommandReply {
        command: cname.to_owned(),
        result: result.to_owned(),
        mav_cmd: None,
        attempts: None,
        detail,
        preflight: None,
    };
    match command {
        Command::StartMission => {
            let mission = targets.mission.as_ref().ok_or(CommandError::NotAvailable {
                command: cname,
                needs: "a vehicle link",
            })?;
            match mission.start().await {
                Ok(()) => Ok(reply("accepted", "armed, AUTO.MISSION".into())),
                Err(MissionError::Refused { result }) => Ok(reply("denied", result)),
                Err(e) => Err(CommandError::Failed {
                    command: cname,
                    detail: e.to_string(),
                }),
            }
        }
        Command::StartExperiment => {
            let offboard = targets
                .offboard
                .as_ref()
                .ok_or(CommandError::NotAvailable {
                    command: cname,
                    needs: "an offboard actor",
                })?;
            let report = offboard.start().await.map_err(|e| CommandError::Failed {
                command: cname,
                detail: e.to_string(),
            })?;
            let mut r = reply(
                if report.passed { "accepted" } else { "denied" },
                if report.passed {
                    "pre-flight check passed; the experiment runs".into()
                } else {
                    "pre-flight check failed".into()
                },
            );
            r.preflight = Some(report);
            Ok(r)
        }
        Command::Abort => {
            if let Some(offboard) = &targets.offboard {
                offboard
                    .abort(format!("abort from {requested_by}"))
                    .await
                    .map_err(|e| CommandError::Failed {
                        command: cname,
                        detail: e.to_string(),
                    })?;
                return Ok(reply(
                    "requested",
                    "the offboard actor stops the stream and commands its on_abort action; \
                     its outcome is on /vehicle/command_outcome"
                        .into(),
                ));
            }
            Err(CommandError::NotAvailable {
                command: cname,
                needs: "an offboard actor (use `land` or `hold` for the vehicle itself)",
            })
        }
        _ => {
            let vehicle = targets.vehicle.as_ref().ok_or(CommandError::NotAvailable {
                command: cname,
                needs: "a vehicle link",
            })?;
            let Some(request) = command.vehicle_request(requested_by) else {
                return Err(CommandError::Failed {
                    command: cname,
                    detail: "not a vehicle command".into(),
                });
            };
            let outcome = vehicle
                .command(request)
                .await
                .map_err(|e| CommandError::Failed {
                    command: cname,
                    detail: e.to_string(),
                })?;
            Ok(CommandReply {
                command: cname.to_owned(),
                result: outcome.result,
                mav_cmd: Some(outcome.command),
                attempts: Some(outcome.attempts),
                detail: String::new(),
                preflight: None,
            })
        }
    }
}
