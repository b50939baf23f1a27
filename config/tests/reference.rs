//! `docs/config.md` and the config structs agree: the same keys, the same defaults, the same
//! types, and the numeric ranges the doc states are the ones validation enforces.
//!
//! The key set of the structs is not a hand-kept list: it is read off a serialized config in
//! which every field is set. That config is built with exhaustive struct literals (no
//! `..Default::default()`), so a field added to any section does not compile here until it is
//! given a value, and then it shows up in the key set and must be documented.

// Helpers outside #[test] fns are not covered by clippy.toml's test allowance.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use parcelgcs_config::{
    BatteryAction, BatteryConfig, BatteryModuleConfig, Compression, Config, ControlConfig,
    DaemonConfig, Iceoryx2Config, McapConfig, MocapConfig, MocapMode, OdometryFrame, OffboardAbort,
    OffboardConfig, OffboardEngage, RerunConfig, RouteConfig, RtkConfig, SigningConfig, Stamping,
    SupervisorConfig, UpAxis, VehicleConfig, ZenohConfig, ZenohMode, parse,
};
use toml::Value;

const DOC: &str = include_str!("../../docs/config.md");

/// A valid config with every field set, `Option`s to `Some` and one route.
fn fully_populated() -> Config {
    Config {
        daemon: DaemonConfig {
            vehicle_name: "parcel7".into(),
            shutdown_deadline_ms: 2000,
        },
        supervisor: SupervisorConfig {
            // The smallest first wait, so that probing the cap's lower bound meets no
            // "cap below first wait" error.
            restart_initial_backoff_ms: 1,
            restart_max_backoff_ms: 5000,
            restart_backoff_multiplier: 1.5,
            restart_reset_after_ms: 20000,
        },
        vehicle: Some(VehicleConfig {
            address: "udpin:0.0.0.0:14540".parse().unwrap(),
            system_id: 250,
            component_id: 191,
            target_system: 2,
            target_component: 1,
            heartbeat_rate_hz: 2.0,
            link_timeout_ms: 4000,
            timesync_rate_hz: 5.0,
            timesync_max_rtt_ms: 20,
            command_timeout_ms: 500,
            command_retries: 5,
            critical: false,
            signing: Some(SigningConfig {
                key_hex: "0123456789abcdef".repeat(4),
                link_id: 3,
                accept_unsigned: true,
            }),
        }),
        route: vec![RouteConfig {
            name: "qgc".into(),
            address: "udpout:127.0.0.1:14550".parse().unwrap(),
            allow_msg_ids: vec![0, 30],
            deny_msg_ids: vec![111],
        }],
        mcap: McapConfig {
            enabled: false,
            dir: PathBuf::from("/var/log/parcelgcs"),
            max_file_size_mb: 512,
            max_file_duration_s: 600,
            chunk_size_kb: 256,
            compression: Compression::None,
            queue_depth: 4096,
        },
        rerun: RerunConfig {
            enabled: false,
            dir: PathBuf::from("rrd"),
            connect_url: Some("rerun+http://127.0.0.1:9876/proxy".into()),
            queue_depth: 2048,
        },
        battery: Some(BatteryConfig {
            can: "slcan:/dev/ttyACM0:115200".parse().unwrap(),
            bitrate_kbps: 500,
            replay_speed: 2.0,
            cells_in_series: 6,
            discharged_cell_v: 3.4,
            cell_hysteresis_v: 0.2,
            discharged_soc_pct: 20,
            soc_hysteresis_pct: 3,
            discharged_flags: vec!["overload".into()],
            discharged_hold_ms: 1000,
            lost_after_ms: 2000,
            warn_discharged: 2,
            return_discharged: 3,
            land_discharged: 4,
            lost_action: BatteryAction::Return,
            on_actor_failure: BatteryAction::Return,
            imbalance_soc_pct: 20,
            imbalance_action: BatteryAction::None,
            module: vec![
                BatteryModuleConfig {
                    node_id: 20,
                    motor: 1,
                    belt: 1,
                    mavlink_battery_id: Some(0),
                },
                BatteryModuleConfig {
                    node_id: 21,
                    motor: 2,
                    belt: 1,
                    mavlink_battery_id: None,
                },
            ],
        }),
        mocap: Some(MocapConfig {
            rigid_body: "parcel7".into(),
            server: "192.0.2.10".into(),
            command_port: 1610,
            mode: MocapMode::Unicast,
            multicast_group: "239.255.42.100".into(),
            local_address: "192.0.2.20".into(),
            data_port: 1611,
            up_axis: UpAxis::Z,
            transit_ms: 1.5,
            dropout_ms: 100,
            keepalive_ms: 500,
            send_odometry: false,
            stamping: Stamping::Arrival,
            odometry_frame: OdometryFrame::Ned,
            position_stddev_m: Some(0.01),
            min_position_stddev_m: 0.002,
            orientation_stddev_rad: 0.1,
            set_ekf2_params: true,
        }),
        rtk: Some(RtkConfig {
            source: "ntrip:caster.local:2101/MOUNT".parse().unwrap(),
            ntrip_version: 1,
            user: Some("rover".into()),
            password: Some("secret".into()),
            gga_interval_s: 5,
            allow_message_types: vec![1005, 1077],
            stale_after_ms: 3000,
            reconnect_initial_ms: 200,
            reconnect_max_ms: 10000,
            replay_frames_per_s: 10.0,
        }),
        offboard: Some(OffboardConfig {
            rate_hz: 100.0,
            warmup_ms: 2000,
            engage: OffboardEngage::RcSwitch,
            engage_timeout_ms: 30000,
            on_abort: OffboardAbort::Hold,
            altitude_m: 1.5,
            takeoff_s: 6.0,
            hold_before_s: 4.0,
            lissajous_s: 30.0,
            hold_after_s: 3.0,
            land_s: 7.0,
            amplitude_north_m: 1.5,
            amplitude_east_m: 0.8,
            amplitude_down_m: 0.3,
            ramp_s: 3.0,
            fence_north_m: 2.0,
            fence_east_m: 1.2,
            fence_ceiling_m: 3.0,
            mocap_min_rate_hz: 50.0,
            estimator_tolerance_m: 0.05,
            battery_min_pct: 60,
            preflight_skip: vec!["batteries".into()],
        }),
        zenoh: Some(ZenohConfig {
            mode: Some(ZenohMode::Client),
            connect: vec!["tls/router.local:7447".into()],
            listen: vec!["tcp/127.0.0.1:7448".into()],
            config_file: Some(PathBuf::from("zenoh.json5")),
            vehicle_name: Some("parcel7-remote".into()),
        }),
        iceoryx2: Some(Iceoryx2Config {
            service_prefix: "lab/parcelgcs".into(),
            history_size: 4,
            subscriber_buffer: 32,
            max_subscribers: 4,
        }),
        control: Some(ControlConfig {
            socket: Some(PathBuf::from("/run/parcelgcs/parcel7.sock")),
            output_dir: PathBuf::from("/srv/parcels"),
            gains_db: Some(PathBuf::from("gains.sqlite")),
            upload_timeout_ms: 500,
            upload_retries: 5,
        }),
    }
}

/// The required keys only: every default shows when this is parsed and serialized again.
const REQUIRED_ONLY: &str = "\
[vehicle]
address = \"udpin:0.0.0.0:14550\"
[vehicle.signing]
key_hex = \"0101010101010101010101010101010101010101010101010101010101010101\"
[[route]]
name = \"qgc\"
address = \"udpout:127.0.0.1:14550\"
[battery]
can = \"socketcan:can0\"
[[battery.module]]
node_id = 10
motor = 1
belt = 1
[mocap]
rigid_body = \"parcel\"
[rtk]
source = \"tcp:127.0.0.1:5000\"
[offboard]
[zenoh]
[iceoryx2]
[control]
";

fn to_value(config: &Config) -> Value {
    Value::try_from(config).expect("a parsed config serializes")
}

/// Every leaf key path of a serialized config; arrays of tables as `route[]`.
fn leaf_keys(value: &Value, prefix: &str, out: &mut BTreeMap<String, Value>) {
    let Value::Table(table) = value else {
        out.insert(prefix.to_owned(), value.clone());
        return;
    };
    for (k, v) in table {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            Value::Array(items) if items.iter().all(Value::is_table) && !items.is_empty() => {
                for item in items {
                    leaf_keys(item, &format!("{path}[]"), out);
                }
            }
            _ => leaf_keys(v, &path, out),
        }
    }
}

fn keys_of(config: &Config) -> BTreeMap<String, Value> {
    let mut out = BTreeMap::new();
    leaf_keys(&to_value(config), "", &mut out);
    out
}

/// One row of a key table in the doc.
#[derive(Debug)]
struct Row {
    key: String,
    ty: String,
    default: String,
    range: String,
}

fn unticked(cell: &str) -> &str {
    cell.trim().trim_start_matches('`').trim_end_matches('`')
}

fn doc_rows() -> Vec<Row> {
    let mut rows = Vec::new();
    let mut in_key_table = false;
    for line in DOC.lines() {
        if !line.starts_with('|') {
            in_key_table = false;
            continue;
        }
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        if cells.first() == Some(&"Key") {
            assert_eq!(
                cells,
                ["Key", "Type", "Default", "Range", "Meaning"],
                "every key table has the same columns"
            );
            in_key_table = true;
            continue;
        }
        if !in_key_table || cells.first().is_some_and(|c| c.starts_with("---")) {
            continue;
        }
        assert_eq!(cells.len(), 5, "a key row has five cells: {line}");
        let key = unticked(cells[0]).to_owned();
        assert!(!cells[4].is_empty(), "`{key}` says what it means");
        rows.push(Row {
            key,
            ty: cells[1].to_owned(),
            default: cells[2].to_owned(),
            range: cells[3].to_owned(),
        });
    }
    rows
}

/// `route[].name` -> the steps to set it in a serialized config, with `[]` as element 0.
fn set(root: &mut Value, key: &str, value: Value) {
    let mut at = root;
    let parts: Vec<&str> = key.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        let (name, element) = match part.strip_suffix("[]") {
            Some(name) => (name, true),
            None => (*part, false),
        };
        let table = at.as_table_mut().expect("a key path goes through tables");
        if i + 1 == parts.len() {
            table.insert(name.to_owned(), value);
            return;
        }
        let next = table
            .get_mut(name)
            .expect("the populated config has every table");
        at = if element {
            next.as_array_mut()
                .and_then(|a| a.first_mut())
                .expect("the populated config has one element in each array of tables")
        } else {
            next
        };
    }
}

fn remove(root: &mut Value, key: &str) {
    let (parent, leaf) = match key.rsplit_once('.') {
        Some((p, l)) => (Some(p), l),
        None => (None, key),
    };
    let mut at = root;
    if let Some(parent) = parent {
        for part in parent.split('.') {
            let (name, element) = match part.strip_suffix("[]") {
                Some(name) => (name, true),
                None => (part, false),
            };
            let next = at.get_mut(name).expect("parent table exists");
            at = if element {
                next.as_array_mut()
                    .and_then(|a| a.first_mut())
                    .expect("one element")
            } else {
                next
            };
        }
    }
    at.as_table_mut().expect("a table").remove(leaf);
}

/// The key as `validate` and the errors name it: `route[].name` is `route[0].name` here.
fn concrete(key: &str) -> String {
    key.replace("[]", "[0]")
}

fn errors_for(value: &Value) -> Vec<parcelgcs_config::ConfigError> {
    let text = toml::to_string(value).expect("a toml value serializes");
    match parse(&text, "probe.toml") {
        Ok(_) => Vec::new(),
        Err(e) => e.0,
    }
}

#[test]
fn the_populated_test_config_is_valid() {
    let text = toml::to_string(&to_value(&fully_populated())).unwrap();
    let parsed = parse(&text, "populated").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        parsed,
        fully_populated(),
        "serializing and parsing again changes nothing"
    );
}

#[test]
fn the_doc_lists_every_key_the_structs_accept_and_no_other() {
    let from_types: Vec<String> = keys_of(&fully_populated()).into_keys().collect();
    let from_doc: Vec<String> = doc_rows().into_iter().map(|r| r.key).collect();
    let mut sorted_doc = from_doc.clone();
    sorted_doc.sort();
    sorted_doc.dedup();
    assert_eq!(
        sorted_doc.len(),
        from_doc.len(),
        "no key is documented twice"
    );
    let missing: Vec<_> = from_types
        .iter()
        .filter(|k| !sorted_doc.contains(k))
        .collect();
    let extra: Vec<_> = sorted_doc
        .iter()
        .filter(|k| !from_types.contains(k))
        .collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "docs/config.md is out of sync with the structs:\n  undocumented keys: {missing:?}\n  \
         documented keys the structs do not have: {extra:?}"
    );
}

#[test]
fn the_doc_states_each_default_as_the_structs_have_it() {
    let config = parse(REQUIRED_ONLY, "required").unwrap_or_else(|e| panic!("{e}"));
    let defaults = keys_of(&config);
    for row in doc_rows() {
        match row.default.as_str() {
            "*required*" => {}
            "*unset*" => assert!(
                !defaults.contains_key(&row.key),
                "`{}` is documented as unset by default but has a default",
                row.key
            ),
            cell => {
                let written = unticked(cell);
                let doc_value = toml::from_str::<toml::Table>(&format!("v = {written}"))
                    .unwrap_or_else(|e| panic!("default of `{}` is not TOML: {e}", row.key))
                    .remove("v")
                    .unwrap();
                assert_eq!(
                    defaults.get(&row.key),
                    Some(&doc_value),
                    "default of `{}` in docs/config.md",
                    row.key
                );
            }
        }
    }
}

#[test]
fn each_key_documented_as_required_is_required() {
    let base: Value = toml::from_str(REQUIRED_ONLY).unwrap();
    let required: Vec<Row> = doc_rows()
        .into_iter()
        .filter(|r| r.default == "*required*")
        .collect();
    assert!(
        required.len() >= 4,
        "address, key_hex, route name and address"
    );
    for row in required {
        let mut without = base.clone();
        remove(&mut without, &row.key);
        let errors = errors_for(&without);
        assert!(
            errors
                .iter()
                .any(|e| e.key == concrete(&row.key) && e.message == "required key is missing"),
            "leaving out `{}` must be refused by name, got {errors:?}",
            row.key
        );
    }
}

#[test]
fn the_doc_states_each_type_as_toml_writes_it() {
    let populated = keys_of(&fully_populated());
    for row in doc_rows() {
        let value = &populated[&row.key];
        let word = row.ty.split_whitespace().next().unwrap_or("");
        let expected = match value {
            Value::String(_) => "string",
            Value::Integer(_) => "integer",
            Value::Float(_) => "float",
            Value::Boolean(_) => "boolean",
            Value::Array(_) => "array",
            other => panic!("`{}` has an unexpected TOML type {other:?}", row.key),
        };
        assert_eq!(word, expected, "type of `{}` in docs/config.md", row.key);
    }
}

/// A numeric range as the doc writes it.
#[derive(Debug, Clone, Copy)]
enum Range {
    Between(f64, f64),
    AtLeast(f64),
    Above(f64),
}

fn numeric_range(cell: &str) -> Option<Range> {
    let r = unticked(cell);
    if let Some(lo) = r.strip_prefix("> ") {
        return lo.parse().ok().map(Range::Above);
    }
    if let Some((lo, hi)) = r.split_once("..=") {
        return Some(Range::Between(lo.parse().ok()?, hi.parse().ok()?));
    }
    r.strip_suffix("..")?.parse().ok().map(Range::AtLeast)
}

#[test]
fn every_numeric_range_in_the_doc_is_the_one_validation_enforces() {
    let base = to_value(&fully_populated());
    let populated = keys_of(&fully_populated());
    let mut probed = 0;
    for row in doc_rows() {
        let Some(range) = numeric_range(&row.range) else {
            continue;
        };
        let is_float = populated[&row.key].is_float();
        let (accepted, refused): (Vec<f64>, Vec<f64>) = match (range, is_float) {
            (Range::Between(lo, hi), false) => (vec![lo, hi], vec![lo - 1.0, hi + 1.0]),
            (Range::AtLeast(lo), false) => (vec![lo], vec![lo - 1.0]),
            (Range::Between(lo, hi), true) => (vec![lo, hi], vec![lo - 1e-6, hi + 1e-6]),
            (Range::AtLeast(lo), true) => (vec![lo], vec![lo - 1e-6]),
            (Range::Above(lo), true) => (vec![lo + 1e-6], vec![lo]),
            (Range::Above(_), false) => panic!("`{}`: `>` ranges are for floats", row.key),
        };
        let value = |x: f64| {
            if is_float {
                Value::Float(x)
            } else {
                Value::Integer(x as i64)
            }
        };
        let key = concrete(&row.key);
        for x in accepted {
            let mut probe = base.clone();
            set(&mut probe, &row.key, value(x));
            let errors = errors_for(&probe);
            assert!(
                errors.iter().all(|e| e.key != key),
                "`{key}` = {x} is inside the documented range {}, but: {errors:?}",
                row.range
            );
        }
        for x in refused {
            let mut probe = base.clone();
            set(&mut probe, &row.key, value(x));
            let errors = errors_for(&probe);
            assert!(
                errors.iter().any(|e| e.key == key && e.line.is_some()),
                "`{key}` = {x} is outside the documented range {}, but was not refused by \
                 name and line: {errors:?}",
                row.range
            );
        }
        probed += 1;
    }
    assert!(
        probed >= 20,
        "the numeric ranges were found in the doc ({probed})"
    );
}
