//! A propulsion module's battery, simulated: charge drawn by the motor's current, the LiPo
//! open-circuit voltage of what is left, the sag of the pack's internal resistance under load
//! and its I²R warming; and (feature `sitl`) the module's UAVCAN power board, which reports it
//! as DroneCAN BatteryInfo and NodeStatus, written as SLCAN bytes for a pty or serial port.
//!
//! Why it exists: the battery actor's safety policy is tested end to end against modules that
//! discharge the way real ones do, sagging most when the motor works hardest (issue 9).
//!
//! Known limits: one resistance for the pack (no RC relaxation after a load step, no
//! temperature dependence of resistance or capacity); the resting-voltage curve is the typical
//! LiPo one, not a fitted cell; no charging. The emitter writes one board per call; a bus
//! arbitration order among boards is not modelled (frames are written in call order).

/// Resting cell voltage against state of charge for a LiPo cell, (charge fraction, volts): the
/// widely published hobby LiPo chart (4.20 V full, 3.84 V at half, 3.27 V empty), linear between.
const OCV_CURVE: [(f64, f64); 21] = [
    (0.00, 3.27),
    (0.05, 3.61),
    (0.10, 3.69),
    (0.15, 3.71),
    (0.20, 3.73),
    (0.25, 3.75),
    (0.30, 3.77),
    (0.35, 3.79),
    (0.40, 3.80),
    (0.45, 3.82),
    (0.50, 3.84),
    (0.55, 3.85),
    (0.60, 3.87),
    (0.65, 3.91),
    (0.70, 3.95),
    (0.75, 3.98),
    (0.80, 4.02),
    (0.85, 4.08),
    (0.90, 4.11),
    (0.95, 4.15),
    (1.00, 4.20),
];

/// 0 °C in kelvin.
const ZERO_CELSIUS_K: f64 = 273.15;

/// A pack's constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryParams {
    pub cells: u32,
    pub capacity_ah: f64,
    /// The whole pack's internal resistance, ohms.
    pub internal_resistance_ohm: f64,
    /// Heat capacity of the pack, J/K.
    pub heat_capacity_j_per_k: f64,
    /// Heat lost to the air per kelvin above ambient, W/K.
    pub cooling_w_per_k: f64,
    pub ambient_c: f64,
}

impl BatteryParams {
    /// A 4S 5200 mAh pack, the common size of a 450–500 class multicopter: 4 × 6 mΩ cells plus wiring and connector,
    /// 24 mΩ in all (a typical measured value for such packs); about 0.55 kg of cells at
    /// ~1 J/(g·K); a few hundredths of a W/K of cooling in the propeller's wash.
    pub fn lipo_4s_5200() -> Self {
        Self {
            cells: 4,
            capacity_ah: 5.2,
            internal_resistance_ohm: 0.024,
            heat_capacity_j_per_k: 550.0,
            cooling_w_per_k: 0.8,
            ambient_c: 20.0,
        }
    }

    /// A LiPo pack of `cells` in series and `capacity_ah`, scaled from [`Self::lipo_4s_5200`]:
    /// a cell's resistance goes inversely with its capacity (the same chemistry with more
    /// electrode area in parallel: 6 mΩ at 5.2 Ah is 31 mΩ·Ah, and 1 Ah hobby cells measure
    /// 20–35 mΩ), the heat capacity with the cells' mass (~0.1 kg per 4S Ah at ~1 J/(g·K)), the
    /// cooling with their surface (mass to the 2/3).
    pub fn lipo(cells: u32, capacity_ah: f64) -> Self {
        let base = Self::lipo_4s_5200();
        let cap = capacity_ah.max(1e-3);
        let per_cell_ohm_ah =
            base.internal_resistance_ohm / f64::from(base.cells) * base.capacity_ah;
        let mass_ratio = (cap * f64::from(cells)) / (base.capacity_ah * f64::from(base.cells));
        Self {
            cells,
            capacity_ah: cap,
            internal_resistance_ohm: per_cell_ohm_ah / cap * f64::from(cells),
            heat_capacity_j_per_k: base.heat_capacity_j_per_k * mass_ratio,
            cooling_w_per_k: base.cooling_w_per_k * mass_ratio.powf(2.0 / 3.0),
            ambient_c: base.ambient_c,
        }
    }

    /// The pack the catalog's propulsion module carries (`battery_cells`,
    /// `battery_capacity_mah`; the default catalog's is a 4S 1000 mAh).
    pub fn from_catalog(module: &parcelgcs_airframe::catalog::PropulsionModule) -> Self {
        Self::lipo(module.battery_cells, module.battery_capacity_mah / 1000.0)
    }
}

/// Resting cell voltage at `soc` (0..=1, clamped).
pub fn cell_ocv(soc: f64) -> f64 {
    let soc = soc.clamp(0.0, 1.0);
    let mut prev = OCV_CURVE[0];
    for &(s, v) in &OCV_CURVE[1..] {
        if soc <= s {
            let t = (soc - prev.0) / (s - prev.0);
            return prev.1 + t * (v - prev.1);
        }
        prev = (s, v);
    }
    prev.1
}

/// One module's battery.
#[derive(Debug, Clone, PartialEq)]
pub struct BatteryModel {
    pub params: BatteryParams,
    used_ah: f64,
    start_soc: f64,
    current_a: f64,
    temperature_c: f64,
    energy_used_wh: f64,
}

impl BatteryModel {
    /// A pack at state of charge `soc` (0..=1), at ambient temperature, unloaded.
    pub fn new(params: BatteryParams, soc: f64) -> Self {
        Self {
            params,
            used_ah: 0.0,
            start_soc: soc.clamp(0.0, 1.0),
            current_a: 0.0,
            temperature_c: params.ambient_c,
            energy_used_wh: 0.0,
        }
    }

    /// Draws `current_a` for `dt_s` seconds (negative currents are clamped to 0: no charging).
    pub fn step(&mut self, current_a: f64, dt_s: f64) {
        let i = current_a.max(0.0);
        let dt = dt_s.max(0.0);
        let v = self.terminal_voltage_at(i);
        self.current_a = i;
        self.used_ah += i * dt / 3600.0;
        self.energy_used_wh += v * i * dt / 3600.0;
        let p = &self.params;
        let heating = i * i * p.internal_resistance_ohm;
        let cooling = p.cooling_w_per_k * (self.temperature_c - p.ambient_c);
        self.temperature_c += (heating - cooling) * dt / p.heat_capacity_j_per_k.max(1e-6);
    }

    /// Draws what a motor needs for `power_w` at the terminals for `dt_s`; returns the current.
    /// From P = V·I with V = E − I·R: I = (E − √(E² − 4RP)) / 2R, the smaller root; a power past
    /// what the pack can give (E²/4R) takes the current at that maximum.
    pub fn step_power(&mut self, power_w: f64, dt_s: f64) -> f64 {
        let e = self.open_circuit_voltage();
        let r = self.params.internal_resistance_ohm.max(1e-9);
        let disc = (e * e - 4.0 * r * power_w.max(0.0)).max(0.0);
        let i = (e - disc.sqrt()) / (2.0 * r);
        self.step(i, dt_s);
        i
    }

    pub fn state_of_charge(&self) -> f64 {
        (self.start_soc - self.used_ah / self.params.capacity_ah.max(1e-9)).clamp(0.0, 1.0)
    }

    pub fn open_circuit_voltage(&self) -> f64 {
        f64::from(self.params.cells) * cell_ocv(self.state_of_charge())
    }

    fn terminal_voltage_at(&self, current_a: f64) -> f64 {
        (self.open_circuit_voltage() - current_a * self.params.internal_resistance_ohm).max(0.0)
    }

    /// The voltage at the terminals under the present load.
    pub fn terminal_voltage(&self) -> f64 {
        self.terminal_voltage_at(self.current_a)
    }

    pub fn current(&self) -> f64 {
        self.current_a
    }

    pub fn temperature_c(&self) -> f64 {
        self.temperature_c
    }

    pub fn remaining_wh(&self) -> f64 {
        // Charge left times the mean resting voltage of what is left, roughly.
        let soc = self.state_of_charge();
        let mean_v = f64::from(self.params.cells) * cell_ocv(soc / 2.0).midpoint(cell_ocv(soc));
        soc * self.params.capacity_ah * mean_v
    }

    pub fn full_wh(&self) -> f64 {
        // 3.7 V nominal per LiPo cell.
        self.params.capacity_ah * 3.7 * f64::from(self.params.cells)
    }

    /// Charge drawn since the start, ampere-hours.
    pub fn used_ah(&self) -> f64 {
        self.used_ah
    }

    pub fn used_wh(&self) -> f64 {
        self.energy_used_wh
    }

    pub fn temperature_k(&self) -> f64 {
        self.temperature_c + ZERO_CELSIUS_K
    }
}

#[cfg(feature = "sitl")]
pub use emitter::*;

#[cfg(feature = "sitl")]
mod emitter {
    use super::BatteryModel;
    use parcelgcs_protocols::dronecan::{
        BatteryInfo, BatteryStatusFlags, CanFrame, Health, MAX_TRANSFER_ID, Message,
        MessageEncodeError, Mode, NodeStatus,
    };
    use parcelgcs_protocols::slcan;

    /// Priority of BatteryInfo broadcasts: 16, the middle of DroneCAN's 0..=31 and what
    /// pydronecan and libuavcan use by default for ordinary messages.
    pub const BATTERY_PRIORITY: u8 = 16;
    /// NodeStatus goes at the lowest priority, 31, as libuavcan sends it.
    pub const NODE_STATUS_PRIORITY: u8 = 31;

    /// One module's power board: its node id and transfer-id counters.
    #[derive(Debug, Clone, PartialEq, Eq)]
    pub struct PowerBoard {
        pub node_id: u8,
        pub battery_id: u8,
        pub model_name: Vec<u8>,
        battery_tid: u8,
        status_tid: u8,
    }

    impl PowerBoard {
        pub fn new(node_id: u8, battery_id: u8) -> Self {
            Self {
                node_id,
                battery_id,
                model_name: b"sim 4S 5200".to_vec(),
                battery_tid: 0,
                status_tid: 0,
            }
        }

        /// What the board would say about `model`, with extra status flags (to play a BMS
        /// fault).
        pub fn battery_info(&self, model: &BatteryModel, flags: BatteryStatusFlags) -> BatteryInfo {
            let soc = (model.state_of_charge() * 100.0).round().clamp(0.0, 100.0) as u8;
            let mut f = flags;
            if model.current() > 0.0 {
                f = f | BatteryStatusFlags::IN_USE;
            }
            BatteryInfo {
                temperature_k: model.temperature_k() as f32,
                voltage_v: model.terminal_voltage() as f32,
                current_a: model.current() as f32,
                average_power_10sec_w: (model.terminal_voltage() * model.current()) as f32,
                remaining_capacity_wh: model.remaining_wh() as f32,
                full_charge_capacity_wh: model.full_wh() as f32,
                hours_to_full_charge_h: 0.0,
                status_flags: f,
                state_of_health_pct: 100,
                state_of_charge_pct: soc,
                state_of_charge_pct_stdev: 2,
                battery_id: self.battery_id,
                model_instance_id: u32::from(self.node_id),
                model_name: self.model_name.clone(),
            }
        }

        /// The frames of one BatteryInfo broadcast.
        pub fn battery_frames(
            &mut self,
            model: &BatteryModel,
            flags: BatteryStatusFlags,
        ) -> Result<Vec<CanFrame>, MessageEncodeError> {
            let m = Message::BatteryInfo(self.battery_info(model, flags));
            let frames = m.to_frames(BATTERY_PRIORITY, self.node_id, self.battery_tid)?;
            self.battery_tid = (self.battery_tid + 1) % (MAX_TRANSFER_ID + 1);
            Ok(frames)
        }

        /// The frame of one NodeStatus broadcast.
        pub fn node_status_frames(
            &mut self,
            uptime_sec: u32,
            health: Health,
            mode: Mode,
        ) -> Result<Vec<CanFrame>, MessageEncodeError> {
            let m = Message::NodeStatus(NodeStatus {
                uptime_sec,
                health,
                mode,
                sub_mode: 0,
                vendor_specific_status_code: 0,
            });
            let frames = m.to_frames(NODE_STATUS_PRIORITY, self.node_id, self.status_tid)?;
            self.status_tid = (self.status_tid + 1) % (MAX_TRANSFER_ID + 1);
            Ok(frames)
        }

        /// BatteryInfo (and, when `with_status`, a NodeStatus) as SLCAN lines appended to `out`.
        pub fn emit_slcan(
            &mut self,
            model: &BatteryModel,
            flags: BatteryStatusFlags,
            uptime_sec: u32,
            with_status: bool,
            out: &mut Vec<u8>,
        ) -> Result<(), MessageEncodeError> {
            for f in self.battery_frames(model, flags)? {
                slcan::encode_frame(&f, out);
            }
            if with_status {
                for f in self.node_status_frames(uptime_sec, Health::Ok, Mode::Operational)? {
                    slcan::encode_frame(&f, out);
                }
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_resting_curve_runs_from_empty_to_full_and_interpolates() {
        assert_eq!(cell_ocv(0.0), 3.27);
        assert_eq!(cell_ocv(1.0), 4.2);
        assert!((cell_ocv(0.525) - 3.845).abs() < 1e-9);
        assert_eq!(cell_ocv(-1.0), 3.27, "clamped");
        let mut last = 0.0;
        for k in 0..=100 {
            let v = cell_ocv(f64::from(k) / 100.0);
            assert!(v >= last, "monotonic at {k} %");
            last = v;
        }
    }

    #[test]
    fn the_terminal_voltage_sags_by_the_current_times_the_resistance() {
        let mut b = BatteryModel::new(BatteryParams::lipo_4s_5200(), 1.0);
        assert!(
            (b.terminal_voltage() - 16.8).abs() < 1e-9,
            "unloaded: 4 × 4.2 V"
        );
        b.step(50.0, 0.0);
        assert!((b.terminal_voltage() - (16.8 - 50.0 * 0.024)).abs() < 1e-9);
    }

    #[test]
    fn charge_drains_by_coulomb_counting() {
        let mut b = BatteryModel::new(BatteryParams::lipo_4s_5200(), 1.0);
        // 26 A for 6 minutes is 2.6 Ah: half of 5.2 Ah.
        for _ in 0..360 {
            b.step(26.0, 1.0);
        }
        assert!((b.state_of_charge() - 0.5).abs() < 1e-9);
        assert!(b.temperature_c() > 20.0, "I²R warms the pack");
    }

    #[test]
    fn a_power_demand_is_met_with_the_current_that_sagged_voltage_needs() {
        let mut b = BatteryModel::new(BatteryParams::lipo_4s_5200(), 0.8);
        let i = b.step_power(400.0, 0.0);
        let v = b.terminal_voltage();
        assert!((v * i - 400.0).abs() < 1e-6, "P = V·I: {v} V × {i} A");
    }

    #[test]
    fn a_weak_module_crosses_the_discharged_threshold_first_under_load() {
        // A module started at 30 % against one at 90 %, both at 30 A: the weak one's cells go
        // under 3.5 V under load while the healthy one's stay above.
        let p = BatteryParams::lipo_4s_5200();
        let (mut weak, mut ok) = (BatteryModel::new(p, 0.30), BatteryModel::new(p, 0.90));
        let mut crossed_at = None;
        for s in 0..300 {
            weak.step(30.0, 1.0);
            ok.step(30.0, 1.0);
            if crossed_at.is_none() && weak.terminal_voltage() / 4.0 < 3.5 {
                crossed_at = Some(s);
            }
        }
        let s = crossed_at.expect("the weak module crossed 3.5 V per cell");
        assert!(s < 200, "within a little over three minutes at 30 A: {s} s");
        assert!(ok.terminal_voltage() / 4.0 > 3.5);
    }

    #[cfg(feature = "sitl")]
    #[test]
    fn the_board_emits_battery_info_and_node_status_that_our_decoder_reads_back() {
        use parcelgcs_protocols::dronecan::{
            BatteryStatusFlags, Message, Reassembler, ReassemblerConfig, known_signature,
        };
        use parcelgcs_protocols::slcan::{SlcanDecoder, SlcanMessage};
        use std::time::Duration;
        let mut model = BatteryModel::new(BatteryParams::lipo_4s_5200(), 0.6);
        model.step(20.0, 1.0);
        let mut board = PowerBoard::new(42, 3);
        let mut bytes = Vec::new();
        board
            .emit_slcan(&model, BatteryStatusFlags::BAD_BATTERY, 7, true, &mut bytes)
            .unwrap();
        let mut dec = SlcanDecoder::new();
        let mut r = Reassembler::new(ReassemblerConfig::default(), known_signature);
        let mut got = Vec::new();
        for m in dec.feed(&bytes) {
            let SlcanMessage::Frame { frame, .. } = m.unwrap() else {
                panic!("frames only");
            };
            if let Some(t) = r.push(&frame, Duration::ZERO).unwrap() {
                assert_eq!(t.id.source_node_id, 42);
                got.push(Message::decode(&t).unwrap().unwrap());
            }
        }
        let [Message::BatteryInfo(b), Message::NodeStatus(n)] = &got[..] else {
            panic!("a battery info and a node status: {got:?}");
        };
        assert!(
            (b.voltage_v - model.terminal_voltage() as f32).abs() < 0.02,
            "float16"
        );
        assert_eq!(b.state_of_charge_pct, 60);
        assert!(b.status_flags.contains(BatteryStatusFlags::BAD_BATTERY));
        assert!(b.status_flags.contains(BatteryStatusFlags::IN_USE));
        assert_eq!(b.battery_id, 3);
        assert_eq!(n.uptime_sec, 7);
        // Transfer ids advance per message type.
        let mut again = Vec::new();
        board
            .emit_slcan(&model, BatteryStatusFlags::default(), 8, false, &mut again)
            .unwrap();
        let first_tail = bytes[bytes.iter().position(|&c| c == b'\r').unwrap() - 2..][..2].to_vec();
        assert_ne!(
            first_tail,
            again[again.iter().position(|&c| c == b'\r').unwrap() - 2..][..2]
        );
    }
}
