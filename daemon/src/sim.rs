//! `parcelgcs sim`: the built-in simulated vehicle as a process, speaking MAVLink 2 over UDP as
//! PX4 SITL does, for the daemon (or QGroundControl, or pymavlink) to fly.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context as _, bail};
use parcelgcs_airframe::{PlanSettings, export, plan};
use parcelgcs_config::MavAddress;
use parcelgcs_sim::sitl::{ServeOptions, SitlConfig, serve};

use crate::parcel::{TablePlatform, load_catalog};

#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// A plan folder written by `parcelgcs plan --out DIR` (reads its drone.json).
    #[arg(long, conflicts_with = "platform")]
    pub plan: Option<PathBuf>,
    /// One of the paper's Table 1 platforms, planned with the default catalog.
    #[arg(long, value_enum, ignore_case = true)]
    pub platform: Option<TablePlatform>,
    /// Where the vehicle talks: `udpout:HOST:PORT` sends to a ground station (as PX4 SITL sends
    /// to 14540), `udpin:ADDR:PORT` waits for one to speak first.
    #[arg(long, default_value = "udpout:127.0.0.1:14540")]
    pub mavlink: String,
    /// Simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// A serial port or pty where the modules' UAVCAN power boards speak SLCAN (BatteryInfo and
    /// NodeStatus per module), as a CANable-style adapter on the vehicle's CAN bus would; point
    /// the daemon's `[battery]` transport at the other end (e.g. of a `socat` pty pair).
    #[arg(long)]
    pub slcan: Option<PathBuf>,
    /// Fit the vehicle with a GNSS receiver (u-blox F9P-like: 3D fix, RTK float and fixed on the
    /// GPS_RTCM_DATA the ground station relays) for outdoor flights; without it the vehicle is
    /// the paper's indoor drone, on the simulator's own motion capture.
    #[arg(long)]
    pub gps: bool,
}

pub fn run(args: &SimArgs) -> anyhow::Result<()> {
    let drone = match (&args.plan, &args.platform) {
        (Some(dir), _) => export::read_drone(dir)?,
        (None, p) => {
            let platform = p.unwrap_or(TablePlatform::A).platform();
            let catalog = load_catalog(None)?;
            plan(&platform.parcel(), &catalog, &PlanSettings::default())
                .context("plan the platform")?
                .drone()
        }
    };
    let address: MavAddress = args
        .mavlink
        .parse()
        .map_err(|e| anyhow::anyhow!("--mavlink: {e}"))?;
    let (bind, peer): (SocketAddr, Option<SocketAddr>) = match address {
        MavAddress::UdpOut(peer) => (([0, 0, 0, 0], 0).into(), Some(peer)),
        MavAddress::UdpIn(local) => (local, None),
        other => bail!("--mavlink {other}: the simulator speaks UDP only (udpin: or udpout:)"),
    };
    let options = ServeOptions {
        bind,
        peer,
        speed: args.speed,
        slcan: args.slcan.clone(),
        ..ServeOptions::default()
    };
    let mut sitl = SitlConfig::default();
    if args.gps {
        // Outdoors: GNSS and compass, no motion capture.
        sitl.gps = Some(parcelgcs_sim::gps::GpsConfig::default());
        sitl.sim.mocap = None;
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let shutdown = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        serve(
            &drone,
            sitl,
            options,
            |local| {
                eprintln!(
                    "parcelgcs sim: simulated vehicle on {local} ({} rotors)",
                    drone.rotors.len()
                )
            },
            shutdown,
        )
        .await
    })?;
    Ok(())
}
