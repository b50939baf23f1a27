//! TIMESYNC: the MAVLink clock-offset exchange, as PX4 runs it (`lib/timesync/Timesync.cpp`).
//!
//! One side sends `TIMESYNC{tc1 = 0, ts1 = its clock}`; the other answers at once with
//! `tc1 = its own clock, ts1 = the request's ts1`. From an answer the requester has three clocks
//! (send, remote, receive) and, assuming a symmetric path, the offset
//! `remote - (send + receive) / 2`. Samples with a round trip over 10 ms are discarded; the rest go
//! through PX4's double exponential smoothing with gains scheduled along a sigmoid over the first
//! 500 samples, after which the estimate counts as converged. Five consecutive samples more than
//! 100 ms from a converged estimate reset the filter (the remote rebooted, say).
//!
//! All clocks are nanoseconds; the caller passes `now`.

/// Round trips above this are not used (PX4: `MAX_RTT_SAMPLE`, 10 ms).
pub const MAX_RTT_SAMPLE_NS: u64 = 10_000_000;
/// A sample this far from a converged estimate counts as a high deviation (PX4: 100 ms).
pub const MAX_DEVIATION_SAMPLE_NS: u64 = 100_000_000;
/// Consecutive high deviations that reset the filter (PX4: 5).
pub const MAX_CONSECUTIVE_HIGH_DEVIATION: u32 = 5;
/// Samples after which the estimate is converged (PX4: `CONVERGENCE_WINDOW`, 500).
pub const CONVERGENCE_WINDOW: u32 = 500;
const ALPHA_GAIN_INITIAL: f64 = 0.05;
const BETA_GAIN_INITIAL: f64 = 0.05;
const ALPHA_GAIN_FINAL: f64 = 0.003;
const BETA_GAIN_FINAL: f64 = 0.003;

/// What one TIMESYNC answer did to the estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimesyncUpdate {
    /// The sample was used.
    Used { rtt_ns: u64, sample_offset_ns: i64 },
    /// The round trip was too long; the sample was discarded.
    HighRtt { rtt_ns: u64 },
    /// The sample was far from a converged estimate; after enough in a row the filter resets.
    HighDeviation { deviation_ns: u64, reset: bool },
    /// The answer's ts1 is from the future or otherwise not ours.
    Invalid,
}

/// The requester's side of TIMESYNC: estimates `remote clock - local clock`.
#[derive(Debug, Clone)]
pub struct TimesyncEstimator {
    offset_ns: f64,
    skew: f64,
    sequence: u32,
    high_deviation: u32,
    convergence_window: u32,
    max_rtt_ns: u64,
    last_rtt_ns: u64,
    discarded_high_rtt: u64,
    resets: u64,
}

impl Default for TimesyncEstimator {
    fn default() -> Self {
        Self::new(MAX_RTT_SAMPLE_NS, CONVERGENCE_WINDOW)
    }
}

impl TimesyncEstimator {
    /// An estimator with PX4's filter and a given round-trip limit and convergence window.
    pub fn new(max_rtt_ns: u64, convergence_window: u32) -> Self {
        Self {
            offset_ns: 0.0,
            skew: 0.0,
            sequence: 0,
            high_deviation: 0,
            convergence_window: convergence_window.max(1),
            max_rtt_ns,
            last_rtt_ns: 0,
            discarded_high_rtt: 0,
            resets: 0,
        }
    }

    /// The request to send now: `(tc1, ts1)`.
    pub fn request(now_ns: u64) -> (i64, i64) {
        (0, now_ns as i64)
    }

    /// The answer to a request: `(tc1, ts1)`, or `None` when the message is itself an answer.
    pub fn answer(request_tc1: i64, request_ts1: i64, now_ns: u64) -> Option<(i64, i64)> {
        (request_tc1 == 0).then_some((now_ns as i64, request_ts1))
    }

    /// Feeds an answer (`tc1` = the remote's clock, `ts1` = our request's send time) received at
    /// `now_ns`.
    pub fn update(&mut self, tc1: i64, ts1: i64, now_ns: u64) -> TimesyncUpdate {
        if ts1 <= 0 || tc1 <= 0 || ts1 as u64 > now_ns {
            return TimesyncUpdate::Invalid;
        }
        let rtt_ns = now_ns - ts1 as u64;
        // remote - midpoint of our send and receive times.
        let sample = tc1 as i128 - ((ts1 as i128 + now_ns as i128) / 2);
        let sample = sample.clamp(i64::MIN as i128, i64::MAX as i128) as i64;
        if rtt_ns >= self.max_rtt_ns {
            self.discarded_high_rtt += 1;
            return TimesyncUpdate::HighRtt { rtt_ns };
        }
        let deviation_ns = (self.offset_ns - sample as f64).abs() as u64;
        if self.converged() && deviation_ns > MAX_DEVIATION_SAMPLE_NS {
            self.high_deviation += 1;
            let reset = self.high_deviation > MAX_CONSECUTIVE_HIGH_DEVIATION;
            if reset {
                self.reset();
            }
            return TimesyncUpdate::HighDeviation {
                deviation_ns,
                reset,
            };
        }
        let (alpha, beta) = if self.converged() {
            (ALPHA_GAIN_FINAL, BETA_GAIN_FINAL)
        } else {
            // PX4's sigmoid from the initial to the final gains over the convergence window.
            let progress = f64::from(self.sequence) / f64::from(self.convergence_window);
            let p = 1.0 - (0.5 * (1.0 - 1.0 / (1.0 - progress))).exp();
            (
                p * ALPHA_GAIN_FINAL + (1.0 - p) * ALPHA_GAIN_INITIAL,
                p * BETA_GAIN_FINAL + (1.0 - p) * BETA_GAIN_INITIAL,
            )
        };
        let prev = self.offset_ns;
        if self.sequence == 0 {
            self.offset_ns = sample as f64;
        } else {
            self.offset_ns = alpha * sample as f64 + (1.0 - alpha) * (self.offset_ns + self.skew);
            self.skew = beta * (self.offset_ns - prev) + (1.0 - beta) * self.skew;
        }
        self.sequence = self.sequence.saturating_add(1);
        self.high_deviation = 0;
        self.last_rtt_ns = rtt_ns;
        TimesyncUpdate::Used {
            rtt_ns,
            sample_offset_ns: sample,
        }
    }

    fn reset(&mut self) {
        self.offset_ns = 0.0;
        self.skew = 0.0;
        self.sequence = 0;
        self.high_deviation = 0;
        self.resets += 1;
    }

    /// `remote clock - local clock`, nanoseconds; meaningful once any sample was used.
    pub fn offset_ns(&self) -> i64 {
        self.offset_ns.round() as i64
    }

    /// Maps a local time to the remote's clock.
    pub fn to_remote(&self, local_ns: u64) -> i64 {
        local_ns as i64 + self.offset_ns()
    }

    /// Maps a remote time to our clock.
    pub fn to_local(&self, remote_ns: i64) -> i64 {
        remote_ns - self.offset_ns()
    }

    pub fn converged(&self) -> bool {
        self.sequence >= self.convergence_window
    }

    pub fn samples(&self) -> u32 {
        self.sequence
    }

    pub fn last_rtt_ns(&self) -> u64 {
        self.last_rtt_ns
    }

    pub fn discarded_high_rtt(&self) -> u64 {
        self.discarded_high_rtt
    }

    pub fn resets(&self) -> u64 {
        self.resets
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A remote whose clock runs `offset` ahead of ours, with one-way delays `up` and `down`.
    fn exchange(
        est: &mut TimesyncEstimator,
        t: u64,
        offset: i64,
        up: u64,
        down: u64,
    ) -> TimesyncUpdate {
        let (tc1, ts1) = TimesyncEstimator::request(t);
        assert_eq!(tc1, 0);
        let remote_now = (t + up) as i64 + offset;
        let (a_tc1, a_ts1) = TimesyncEstimator::answer(tc1, ts1, remote_now as u64).unwrap();
        est.update(a_tc1, a_ts1, t + up + down)
    }

    #[test]
    fn an_answer_carries_the_request_ts1_and_the_local_clock() {
        assert_eq!(TimesyncEstimator::answer(0, 1234, 99), Some((99, 1234)));
        assert_eq!(
            TimesyncEstimator::answer(5, 1234, 99),
            None,
            "answers are not answered"
        );
    }

    #[test]
    fn a_symmetric_path_gives_the_exact_offset_from_one_sample() {
        let mut est = TimesyncEstimator::default();
        let u = exchange(&mut est, 1_000_000_000, 5_000_000_000, 2_000_000, 2_000_000);
        assert_eq!(
            u,
            TimesyncUpdate::Used {
                rtt_ns: 4_000_000,
                sample_offset_ns: 5_000_000_000
            }
        );
        assert_eq!(est.offset_ns(), 5_000_000_000);
        assert_eq!(est.to_remote(10), 5_000_000_010);
        assert_eq!(est.to_local(5_000_000_010), 10);
    }

    #[test]
    fn an_asymmetric_path_biases_by_half_the_asymmetry() {
        let mut est = TimesyncEstimator::default();
        exchange(&mut est, 1_000_000_000, -300, 3_000_000, 1_000_000);
        // remote = t + up + off; midpoint = t + (up + down) / 2 → bias (up - down) / 2 = 1 ms.
        assert_eq!(est.offset_ns(), -300 + 1_000_000);
    }

    #[test]
    fn round_trips_over_ten_ms_are_discarded_as_px4_does() {
        let mut est = TimesyncEstimator::default();
        let u = exchange(&mut est, 1_000_000_000, 42, 6_000_000, 6_000_000);
        assert_eq!(u, TimesyncUpdate::HighRtt { rtt_ns: 12_000_000 });
        assert_eq!(est.samples(), 0);
        assert_eq!(est.discarded_high_rtt(), 1);
    }

    #[test]
    fn the_estimate_converges_after_the_window_and_tracks_a_jittery_offset() {
        let mut est = TimesyncEstimator::default();
        let offset = 123_456_789;
        let mut t = 1_000_000_000u64;
        for i in 0..CONVERGENCE_WINDOW {
            assert!(!est.converged());
            // ±0.5 ms of path asymmetry, alternating.
            let (up, down) = if i % 2 == 0 {
                (1_500_000, 500_000)
            } else {
                (500_000, 1_500_000)
            };
            exchange(&mut est, t, offset, up, down);
            t += 100_000_000;
        }
        assert!(est.converged());
        assert!(
            (est.offset_ns() - offset).abs() < 100_000,
            "within 0.1 ms: {}",
            est.offset_ns()
        );
    }

    #[test]
    fn a_remote_clock_jump_resets_the_filter_after_five_far_samples() {
        let mut est = TimesyncEstimator::new(MAX_RTT_SAMPLE_NS, 10);
        let mut t = 1_000_000_000u64;
        for _ in 0..10 {
            exchange(&mut est, t, 1000, 1_000_000, 1_000_000);
            t += 100_000_000;
        }
        assert!(est.converged());
        let mut resets = 0;
        for _ in 0..6 {
            if let TimesyncUpdate::HighDeviation { reset: true, .. } =
                exchange(&mut est, t, 9_000_000_000, 1_000_000, 1_000_000)
            {
                resets += 1;
            }
            t += 100_000_000;
        }
        assert_eq!(resets, 1);
        assert!(!est.converged());
        exchange(&mut est, t, 9_000_000_000, 1_000_000, 1_000_000);
        assert_eq!(
            est.offset_ns(),
            9_000_000_000,
            "first sample after a reset is taken as is"
        );
    }

    #[test]
    fn answers_from_the_future_are_invalid() {
        let mut est = TimesyncEstimator::default();
        assert_eq!(est.update(10, 2_000, 1_000), TimesyncUpdate::Invalid);
        assert_eq!(est.update(0, 500, 1_000), TimesyncUpdate::Invalid);
    }
}
