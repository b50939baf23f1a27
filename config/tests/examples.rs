//! Every example file under `config/examples/` loads, and the resolved config that
//! `parcelgcs config check` prints loads again to the same config.

// Helpers outside #[test] fns are not covered by clippy.toml's test allowance.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use parcelgcs_config::{Config, MavAddress, load, parse};

fn examples() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| entry.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
}

fn load_ok(path: &Path) -> Config {
    load(path).unwrap_or_else(|e| panic!("{} must load:\n{e}", path.display()))
}

#[test]
fn every_example_file_loads() {
    let files = examples();
    let names: Vec<_> = files
        .iter()
        .filter_map(|p| p.file_name()?.to_str().map(str::to_owned))
        .collect();
    assert!(
        names.contains(&"minimal.toml".to_owned()) && names.contains(&"sitl.toml".to_owned()),
        "the two examples are there: {names:?}"
    );
    for path in &files {
        load_ok(path);
    }
}

#[test]
fn the_resolved_config_of_every_example_loads_back_to_the_same_config() {
    for path in examples() {
        let config = load_ok(&path);
        let resolved = config.to_toml_string();
        let again = parse(&resolved, "resolved")
            .unwrap_or_else(|e| panic!("resolved {} must parse:\n{e}\n{resolved}", path.display()));
        assert_eq!(again, config, "{}", path.display());
    }
}

#[test]
fn the_minimal_example_is_one_vehicle_with_every_default() {
    let config = load_ok(&Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/minimal.toml"));
    let vehicle = config.vehicle.clone().expect("a vehicle");
    assert_eq!(
        vehicle,
        parcelgcs_config::VehicleConfig::new("udpin:0.0.0.0:14550".parse().unwrap())
    );
    assert_eq!(
        Config {
            vehicle: None,
            ..config
        },
        Config::default(),
        "everything but the vehicle is default"
    );
}

#[test]
fn the_sitl_example_listens_on_px4s_api_link_and_routes_to_qgroundcontrol() {
    let config = load_ok(&Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/sitl.toml"));
    let vehicle = config.vehicle.expect("a vehicle");
    assert_eq!(
        vehicle.address,
        "udpin:0.0.0.0:14540".parse::<MavAddress>().unwrap()
    );
    assert_eq!(config.route.len(), 1);
    assert_eq!(config.route[0].name, "qgc");
    assert_eq!(
        config.route[0].address,
        "udpout:127.0.0.1:14550".parse::<MavAddress>().unwrap()
    );
}

#[test]
fn the_resolved_config_fills_in_defaults_and_hides_the_signing_key() {
    let key = "5a".repeat(32);
    let text = format!(
        "[vehicle]\naddress = \"serial:/dev/ttyACM0:921600\"\n[vehicle.signing]\nkey_hex = \"{key}\"\n"
    );
    let config = parse(&text, "t").unwrap();
    let resolved = config.to_toml_string();
    assert!(
        resolved.contains("shutdown_deadline_ms = 3000"),
        "{resolved}"
    );
    assert!(resolved.contains("compression = \"zstd\""), "{resolved}");
    assert!(
        resolved.contains("address = \"serial:/dev/ttyACM0:921600\""),
        "{resolved}"
    );
    assert!(
        !resolved.contains(&key),
        "the key must not be printed: {resolved}"
    );
    assert!(resolved.contains("key_hex = \"<redacted>\""), "{resolved}");
    assert_eq!(config.vehicle.unwrap().signing.unwrap().key(), [0x5a; 32]);
}
