//! A simulated RTK base station: RTCM3 corrections as a u-blox or Septentrio base sends them, over
//! a TCP server (a "TCP client" source connects to it), an NTRIP-like caster (v1 `ICY 200 OK` or
//! v2 chunked, with a mountpoint and basic authentication), or any byte sink such as a pty.
//!
//! What it owns:
//! - [`BaseStation`]: the pure generator. Each epoch is message 1005 (antenna position) followed
//!   by MSM7 of GPS, GLONASS, Galileo and BeiDou, with satellite counts of a clear sky (10, 7, 8
//!   and 7 satellites, two signals each). That makes MSM7 frames of about 170 to 270 bytes: most
//!   exceed the 180 bytes of one GPS_RTCM_DATA, as real ones do. Observation values drift from
//!   epoch to epoch with a seeded generator, so every run emits the same bytes.
//! - [`serve_tcp`]: every accepted client gets the epoch stream at the epoch period.
//! - [`serve_ntrip`]: a caster for one mountpoint. A wrong mountpoint gets the source table, a
//!   wrong password `401 Unauthorized`, like RTKLIB and SNIP do; GGA lines from the rover are
//!   counted ([`CasterStats`]).
//! - [`emit`]: the epoch stream into any `AsyncWrite` (a serial pty, a file).
//!
//! Known limits: the observations are not physically consistent (no orbit model): they are
//! realistic in size, structure and CRC, which is what a relay and PX4's reassembly see. The
//! simulated vehicle's GPS module ([`super::gps`]) reassembles and counts them, and treats a
//! station message plus observations arriving in time as complete corrections; it does not solve
//! positions from their contents.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use parcelgcs_protocols::ntrip::base64;
use parcelgcs_protocols::rtcm::Constellation;
use parcelgcs_protocols::rtcm::encode_frame;
use parcelgcs_protocols::rtcm::messages::{MessageError, Msm, MsmCell, MsmSatellite, StationArp};
use tokio::io::{AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// One epoch per second: the rate of RTK bases' MSM output (u-blox ZED-F9P base default, 1 Hz).
pub const DEFAULT_EPOCH_PERIOD: Duration = Duration::from_secs(1);

/// The base's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseConfig {
    /// DF003.
    pub station_id: u16,
    /// Antenna reference point, ECEF metres. The default is PX4 SITL's home (47.397742 N,
    /// 8.545594 E, 488 m), where the simulated vehicle flies.
    pub ecef_m: [f64; 3],
    /// Satellites per constellation (GPS, GLONASS, Galileo, BeiDou); 0 leaves it out.
    pub satellites: [u8; 4],
    /// Seed of the observation drift.
    pub seed: u64,
}

impl Default for BaseConfig {
    fn default() -> Self {
        Self {
            station_id: 42,
            ecef_m: [4_283_594.48, 643_633.98, 4_675_812.41],
            satellites: [10, 7, 8, 7],
            seed: 0x5254_4b42,
        }
    }
}

/// The pure generator of the base's messages.
#[derive(Debug, Clone)]
pub struct BaseStation {
    config: BaseConfig,
    /// GPS time of week of the next epoch, ms.
    tow_ms: u32,
    rng: u64,
    epochs: u64,
}

/// The constellations and their two signal ids (RTCM 10403.3 tables 3.5-91 to -108: GPS 1C/2W,
/// GLONASS 1C/2C, Galileo 1C/7Q, BeiDou 2I/7I).
const SIGNALS: [(Constellation, [u8; 2]); 4] = [
    (Constellation::Gps, [2, 9]),
    (Constellation::Glonass, [2, 8]),
    (Constellation::Galileo, [2, 15]),
    (Constellation::Beidou, [2, 14]),
];

/// GPS ms in a week, where the 30-bit epoch time wraps.
const WEEK_MS: u32 = 604_800_000;

impl BaseStation {
    pub fn new(config: BaseConfig) -> Self {
        let rng = config.seed | 1;
        Self {
            config,
            tow_ms: 345_600_000,
            rng,
            epochs: 0,
        }
    }

    /// Epochs generated so far.
    pub fn epochs(&self) -> u64 {
        self.epochs
    }

    fn next(&mut self) -> u64 {
        // xorshift64*: deterministic, good enough for drifting observation values.
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn spread(&mut self, half_range: i64) -> i64 {
        let span = (2 * half_range + 1) as u64;
        (self.next() % span) as i64 - half_range
    }

    /// The framed messages of the next epoch, in sending order: 1005, then one MSM7 per
    /// constellation (the last one with the multiple-message bit clear).
    pub fn epoch(&mut self) -> Result<Vec<Vec<u8>>, MessageError> {
        let mut frames = Vec::with_capacity(5);
        let arp = StationArp {
            station_id: self.config.station_id,
            itrf_year: 0,
            gps: true,
            glonass: true,
            galileo: true,
            non_physical: false,
            single_receiver_oscillator: true,
            quarter_cycle: 0,
            ecef_m: self.config.ecef_m,
            antenna_height_m: None,
        };
        frames.push(frame(&arp.encode()?)?);
        let present: Vec<(Constellation, [u8; 2], u8)> = SIGNALS
            .iter()
            .zip(self.config.satellites)
            .filter(|(_, n)| *n > 0)
            .map(|(&(c, s), n)| (c, s, n.min(32)))
            .collect();
        let count = present.len();
        for (i, (constellation, signals, nsat)) in present.into_iter().enumerate() {
            let msm = self.msm7(constellation, signals, nsat, i + 1 < count);
            frames.push(frame(&msm.encode()?)?);
        }
        self.tow_ms = (self.tow_ms + 1000) % WEEK_MS;
        self.epochs += 1;
        Ok(frames)
    }

    fn msm7(
        &mut self,
        constellation: Constellation,
        signals: [u8; 2],
        nsat: u8,
        more: bool,
    ) -> Msm {
        let satellites: Vec<MsmSatellite> = (0..nsat)
            .map(|i| MsmSatellite {
                id: 1 + i * 2,
                rough_range_ms: 66 + (i % 10),
                extended_info: if constellation == Constellation::Glonass {
                    (i % 14) + 1
                } else {
                    0
                },
                rough_range_mod_ms: (self.next() % 1024) as u16,
                rough_phase_range_rate: self.spread(800) as i16,
            })
            .collect();
        let mut cells = Vec::with_capacity(usize::from(nsat) * 2);
        for s in &satellites {
            for &signal in &signals {
                cells.push(MsmCell {
                    satellite: s.id,
                    signal,
                    fine_pseudorange: self.spread(500_000) as i32,
                    fine_phase_range: self.spread(8_000_000) as i32,
                    lock_time: 600,
                    half_cycle: false,
                    cnr: 640 + (self.next() % 160) as u16,
                    fine_phase_range_rate: self.spread(16_000) as i16,
                });
            }
        }
        let epoch_time = match constellation {
            // GLONASS: day of week (3 bits) above the time of day in ms (27 bits), Moscow time.
            Constellation::Glonass => {
                let t = (self.tow_ms + 3 * 3_600_000 - 18_000) % WEEK_MS;
                ((t / 86_400_000) << 27) | (t % 86_400_000)
            }
            // BeiDou time is GPS time minus 14 s.
            Constellation::Beidou => (self.tow_ms + WEEK_MS - 14_000) % WEEK_MS,
            _ => self.tow_ms,
        };
        Msm {
            constellation,
            level: 7,
            station_id: self.config.station_id,
            epoch_time,
            multiple_message: more,
            iods: 0,
            clock_steering: 0,
            external_clock: 0,
            smoothing: false,
            smoothing_interval: 0,
            satellites,
            signals: signals.to_vec(),
            cells,
        }
    }
}

fn frame(body: &[u8]) -> Result<Vec<u8>, MessageError> {
    // Bodies of at most 32 satellites x 2 signals stay far below the 1023-byte limit; the error
    // is mapped for completeness.
    encode_frame(body).map_err(|_| MessageError::TooManyCells {
        satellites: 64,
        signals: 2,
    })
}

/// Writes one epoch per `period` into `sink` until `shutdown` completes or the sink fails.
/// Returns the number of epochs written.
pub async fn emit<W: AsyncWrite + Unpin>(
    sink: &mut W,
    config: BaseConfig,
    period: Duration,
    shutdown: impl std::future::Future<Output = ()>,
) -> std::io::Result<u64> {
    let mut base = BaseStation::new(config);
    let mut tick = tokio::time::interval(period);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => return Ok(base.epochs()),
            _ = tick.tick() => {
                let frames = base.epoch().map_err(std::io::Error::other)?;
                sink.write_all(&frames.concat()).await?;
                sink.flush().await?;
            }
        }
    }
}

/// Serves the epoch stream to every client that connects, until `shutdown` completes.
pub async fn serve_tcp(
    listener: TcpListener,
    config: BaseConfig,
    period: Duration,
    shutdown: impl std::future::Future<Output = ()>,
) {
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => {
                let _ = stop_tx.send(true);
                return;
            }
            accepted = listener.accept() => {
                let Ok((mut stream, _)) = accepted else { continue };
                let config = config.clone();
                let mut stop = stop_rx.clone();
                tokio::spawn(async move {
                    let _ = emit(&mut stream, config, period, async move {
                        let _ = stop.wait_for(|s| *s).await;
                    })
                    .await;
                });
            }
        }
    }
}

/// The caster's one mountpoint and its credentials.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CasterConfig {
    pub mountpoint: String,
    /// `None`: no authentication asked.
    pub credentials: Option<(String, String)>,
}

/// What the caster saw, shared with the test that runs it.
#[derive(Debug, Default)]
pub struct CasterStats {
    pub connections: AtomicU64,
    pub refused_mountpoint: AtomicU64,
    pub refused_credentials: AtomicU64,
    /// `$..GGA` sentences received from rovers (in a header or on the connection).
    pub gga_sentences: AtomicU64,
}

/// The longest request header the caster reads.
const MAX_REQUEST: usize = 8 * 1024;

/// An NTRIP caster for one mountpoint: v1 clients (no `Ntrip-Version` header) get `ICY 200 OK`
/// and the raw stream, v2 clients an HTTP/1.1 chunked body.
pub async fn serve_ntrip(
    listener: TcpListener,
    caster: CasterConfig,
    config: BaseConfig,
    period: Duration,
    stats: Arc<CasterStats>,
    shutdown: impl std::future::Future<Output = ()>,
) {
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => {
                let _ = stop_tx.send(true);
                return;
            }
            accepted = listener.accept() => {
                let Ok((stream, _)) = accepted else { continue };
                let (caster, config, stats) = (caster.clone(), config.clone(), stats.clone());
                let stop = stop_rx.clone();
                tokio::spawn(async move {
                    let _ = ntrip_client(stream, caster, config, period, stats, stop).await;
                });
            }
        }
    }
}

fn count_gga(text: &[u8], stats: &CasterStats) {
    let n = text.windows(4).filter(|w| w.ends_with(b"GGA,")).count();
    stats.gga_sentences.fetch_add(n as u64, Ordering::Relaxed);
}

async fn ntrip_client(
    mut stream: TcpStream,
    caster: CasterConfig,
    config: BaseConfig,
    period: Duration,
    stats: Arc<CasterStats>,
    mut stop: tokio::sync::watch::Receiver<bool>,
) -> std::io::Result<()> {
    stats.connections.fetch_add(1, Ordering::Relaxed);
    let mut request = Vec::new();
    let mut buf = [0u8; 1024];
    let end = loop {
        let n = stream.read(&mut buf).await?;
        if n == 0 {
            return Ok(());
        }
        request.extend_from_slice(buf.get(..n).unwrap_or_default());
        if let Some(at) = request.windows(4).position(|w| w == b"\r\n\r\n") {
            break at + 4;
        }
        if request.len() > MAX_REQUEST {
            return Ok(());
        }
    };
    count_gga(&request, &stats);
    let head = String::from_utf8_lossy(request.get(..end).unwrap_or_default()).into_owned();
    let mut lines = head.split("\r\n");
    let path = lines
        .next()
        .and_then(|l| l.split(' ').nth(1))
        .unwrap_or("/")
        .trim_start_matches('/')
        .to_owned();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(n, v)| (n.trim().to_ascii_lowercase(), v.trim().to_owned()))
        .collect();
    let header = |name: &str| headers.iter().find(|(n, _)| n == name).map(|(_, v)| v);
    let v2 = header("ntrip-version").is_some_and(|v| v.contains("2.0"));

    if path != caster.mountpoint {
        stats.refused_mountpoint.fetch_add(1, Ordering::Relaxed);
        let table = format!(
            "STR;{0};{0};RTCM 3.3;1005(10),1077(1),1087(1),1097(1),1127(1);2;GPS+GLO+GAL+BDS;SIM;SIM;47.40;8.55;0;0;sim;none;B;N;9600;\r\nENDSOURCETABLE\r\n",
            caster.mountpoint
        );
        let reply = if v2 {
            format!(
                "HTTP/1.1 200 OK\r\nNtrip-Version: Ntrip/2.0\r\nContent-Type: gnss/sourcetable\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{table}",
                table.len()
            )
        } else {
            format!(
                "SOURCETABLE 200 OK\r\nContent-Type: text/plain\r\nContent-Length: {}\r\n\r\n{table}",
                table.len()
            )
        };
        stream.write_all(reply.as_bytes()).await?;
        return Ok(());
    }
    if let Some((user, password)) = &caster.credentials {
        let expected = format!("Basic {}", base64(format!("{user}:{password}").as_bytes()));
        if header("authorization") != Some(&expected) {
            stats.refused_credentials.fetch_add(1, Ordering::Relaxed);
            let reply = if v2 {
                "HTTP/1.1 401 Unauthorized\r\nNtrip-Version: Ntrip/2.0\r\nWWW-Authenticate: Basic realm=\"/sim\"\r\nConnection: close\r\n\r\n"
            } else {
                "HTTP/1.0 401 Unauthorized\r\nWWW-Authenticate: Basic realm=\"/sim\"\r\n\r\n"
            };
            stream.write_all(reply.as_bytes()).await?;
            return Ok(());
        }
    }
    if v2 {
        stream
            .write_all(
                b"HTTP/1.1 200 OK\r\nNtrip-Version: Ntrip/2.0\r\nContent-Type: gnss/data\r\nTransfer-Encoding: chunked\r\nCache-Control: no-store\r\n\r\n",
            )
            .await?;
    } else {
        stream.write_all(b"ICY 200 OK\r\n").await?;
    }
    // Bytes after the request header: a v1 rover's GGA line.
    count_gga(request.get(end..).unwrap_or_default(), &stats);

    let mut base = BaseStation::new(config);
    let mut tick = tokio::time::interval(period);
    loop {
        tokio::select! {
            _ = stop.changed() => return Ok(()),
            n = stream.read(&mut buf) => {
                let n = n?;
                if n == 0 {
                    return Ok(());
                }
                count_gga(buf.get(..n).unwrap_or_default(), &stats);
            }
            _ = tick.tick() => {
                let data = base.epoch().map_err(std::io::Error::other)?.concat();
                if v2 {
                    stream.write_all(format!("{:X}\r\n", data.len()).as_bytes()).await?;
                    stream.write_all(&data).await?;
                    stream.write_all(b"\r\n").await?;
                } else {
                    stream.write_all(&data).await?;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parcelgcs_protocols::rtcm::{Framer, gps_rtcm::FRAGMENT_LEN};

    #[test]
    fn an_epoch_is_1005_and_four_msm7_with_valid_crcs_most_above_180_bytes() {
        let mut base = BaseStation::new(BaseConfig::default());
        let frames = base.epoch().unwrap();
        let mut framer = Framer::new();
        framer.push(&frames.concat());
        let mut numbers = Vec::new();
        while let Some(f) = framer.next_frame() {
            numbers.push((f.message_number().unwrap(), f.len()));
        }
        let ids: Vec<u16> = numbers.iter().map(|n| n.0).collect();
        assert_eq!(ids, vec![1005, 1077, 1087, 1097, 1127]);
        assert_eq!(framer.stats().crc_failures, 0, "every frame's CRC checks");
        let big = numbers.iter().filter(|n| n.1 > FRAGMENT_LEN).count();
        assert!(big >= 3, "most MSM7 frames exceed 180 bytes: {numbers:?}");
    }

    #[test]
    fn the_same_seed_emits_the_same_bytes_and_epochs_differ() {
        let mut a = BaseStation::new(BaseConfig::default());
        let mut b = BaseStation::new(BaseConfig::default());
        let (a1, b1) = (a.epoch().unwrap(), b.epoch().unwrap());
        assert_eq!(a1, b1);
        assert_ne!(a.epoch().unwrap(), a1, "observations drift between epochs");
    }
}
