//! The files a plan writes: each parsed back by an independent reader (the toml crate, serde_json,
//! Gazebo's own `ign sdf -k`, Python's XML parser) and checked against the plan's numbers.

// Test helpers outside #[test] functions unwrap too: a failure there is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use parcelgcs_airframe::export::{self, gazebo, px4, svg, text};
use parcelgcs_airframe::generator::Plan;
use parcelgcs_airframe::{Catalog, Parcel, PlanSettings, Platform, Spin, plan};

fn plan_for(p: Platform) -> Plan {
    plan(
        &p.parcel(),
        &Catalog::default_catalog().unwrap(),
        &PlanSettings::default(),
    )
    .unwrap()
}

fn out_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn the_layout_csv_lists_every_motor_w_r_t_the_imu() {
    let pl = plan_for(Platform::C);
    let csv = text::layout_csv(&pl);
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("motor,x_m,y_m,z_m,direction,edge"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 6);
    for (row, m) in rows.iter().zip(&pl.layout.modules) {
        let x: f64 = row[1].parse().unwrap();
        let y: f64 = row[2].parse().unwrap();
        assert!((x - m.hub_m.x).abs() < 1e-6 && (y - m.hub_m.y).abs() < 1e-6);
        assert_eq!(row[4], if m.spin == Spin::Cw { "CW" } else { "CCW" });
    }
}

#[test]
fn the_geometry_toml_parses_with_px4_s_fields_and_positions_from_the_cog() {
    let pl = plan_for(Platform::D);
    let doc: toml::Table = toml::from_str(&px4::geometry_toml(&pl)).unwrap();
    assert_eq!(doc["info"]["key"].as_str(), Some("pd6"));
    assert!(
        doc["info"]["description"]
            .as_str()
            .unwrap()
            .contains("6 modules")
    );
    assert_eq!(doc["rotor_default"]["Ct"].as_float(), Some(1.0));
    assert_eq!(doc["rotor_default"]["Cm"].as_float(), Some(0.016));
    let rotors = doc["rotors"].as_array().unwrap();
    assert_eq!(rotors.len(), 6);
    for (r, m) in rotors.iter().zip(&pl.layout.modules) {
        let pos: Vec<f64> = r["position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_float().unwrap())
            .collect();
        let want = m.hub_m - pl.mass.cog_m;
        for k in 0..3 {
            assert!((pos[k] - want[k]).abs() < 1e-6);
        }
        let dir = r["direction"].as_str().unwrap();
        assert_eq!(dir, if m.spin == Spin::Ccw { "CCW" } else { "CW" });
    }
}

#[test]
fn the_mixer_header_holds_the_normalised_table_and_the_mix_file_selects_it() {
    let pl = plan_for(Platform::C);
    let table = px4::plan_mix(&pl).unwrap().table();
    let header = px4::mixer_header(&pl).unwrap();
    let rows: Vec<[f64; 4]> = header
        .lines()
        .filter(|l| l.trim_start().starts_with("{ "))
        .map(|l| {
            let v: Vec<f64> = l
                .trim()
                .trim_start_matches('{')
                .trim_end_matches("},")
                .split(',')
                .map(|s| s.trim().parse().unwrap())
                .collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect();
    assert_eq!(rows.len(), 6);
    for (got, want) in rows.iter().zip(&table) {
        for k in 0..4 {
            assert!((got[k] - want[k]).abs() < 1e-6);
        }
    }
    // Every rotor lifts equally (PX4 normalises thrust to 1 for a symmetric layout), and the
    // yaw column's sign is the spin's (CCW +).
    for (row, m) in table.iter().zip(&pl.layout.modules) {
        assert!((row[3] - 1.0).abs() < 1e-9, "{row:?}");
        assert_eq!(row[2] > 0.0, m.spin == Spin::Ccw, "{row:?}");
    }
    assert_eq!(
        px4::mix_file(&pl).lines().last(),
        Some("R: pd6 10000 10000 10000 0")
    );
}

#[test]
fn the_params_file_holds_px4_control_allocation_with_km_signed_by_spin() {
    let pl = plan_for(Platform::A);
    let file = px4::params_file(&pl);
    let mut params = std::collections::HashMap::new();
    for line in file.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<&str> = line.split('\t').collect();
        assert_eq!(f.len(), 5, "{line}");
        assert_eq!((f[0], f[1]), ("1", "1"));
        params.insert(
            f[2].to_string(),
            (f[3].parse::<f64>().unwrap(), f[4].to_string()),
        );
    }
    assert_eq!(params["CA_AIRFRAME"], (0.0, "6".into()));
    assert_eq!(params["CA_ROTOR_COUNT"], (6.0, "6".into()));
    for (i, m) in pl.layout.modules.iter().enumerate() {
        let km = params[&format!("CA_ROTOR{i}_KM")].0;
        assert_eq!(km > 0.0, m.spin == Spin::Ccw, "PX4: KM positive for CCW");
        assert!((km.abs() - 0.016).abs() < 1e-6);
        let px = params[&format!("CA_ROTOR{i}_PX")].0;
        assert!((px - (m.hub_m.x - pl.mass.cog_m.x)).abs() < 1e-6);
        let pz = params[&format!("CA_ROTOR{i}_PZ")].0;
        assert!((pz - (m.hub_m.z - pl.mass.cog_m.z)).abs() < 1e-6);
        assert!((params[&format!("CA_ROTOR{i}_CT")].0 - 8.34).abs() < 1e-5);
        assert_eq!(params[&format!("CA_ROTOR{i}_CT")].1, "9");
    }
}

/// `ign sdf -k` (Debian packages ignition-tools, sdformat-sdf, libsdformat12-12,
/// libsdformat-dev; see .ci/apt-packages.txt). A missing tool fails the test.
fn ign_check(path: &Path) {
    let out = Command::new("ign")
        .args(["sdf", "-k"])
        .arg(path)
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run `ign sdf -k` ({e}): install the packages in .ci/apt-packages.txt")
        });
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stdout.contains("Valid."),
        "ign sdf -k rejected {}:\n{stdout}\n{stderr}",
        path.display()
    );
}

#[test]
fn the_sdf_of_every_platform_passes_ign_sdf_check() {
    for p in Platform::ALL {
        let pl = plan_for(p);
        let dir = out_dir(&format!("sdf_{}", p.name()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("model.sdf");
        std::fs::write(&path, gazebo::sdf(&pl)).unwrap();
        ign_check(&path);
    }
}

#[test]
fn ign_sdf_check_rejects_a_broken_model_so_the_check_can_fail() {
    let pl = plan_for(Platform::A);
    let broken = gazebo::sdf(&pl).replace(
        "<parent>base_link</parent>",
        "<parent>no_such_link</parent>",
    );
    let dir = out_dir("sdf_broken");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("model.sdf");
    std::fs::write(&path, broken).unwrap();
    let out = Command::new("ign")
        .args(["sdf", "-k"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(!String::from_utf8_lossy(&out.stdout).contains("Valid."));
}

#[test]
fn the_sdf_links_add_up_to_the_planned_mass() {
    let pl = plan_for(Platform::B);
    let sdf = gazebo::sdf(&pl);
    let total: f64 = sdf
        .split("<mass>")
        .skip(1)
        .map(|s| s.split("</mass>").next().unwrap().parse::<f64>().unwrap())
        .sum();
    assert!(
        (total - pl.mass.mass_kg).abs() < 1e-5,
        "{total} vs {}",
        pl.mass.mass_kg
    );
    assert_eq!(sdf.matches("libgazebo_motor_model.so").count(), 6);
    assert_eq!(
        sdf.matches("<turningDirection>ccw</turningDirection>")
            .count(),
        3
    );
}

/// Python's XML parser (the venv's interpreter) as an independent reader of the launch file and
/// the SVG.
fn python_parses_xml(path: &Path) -> String {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    let out = Command::new(&python)
        .args([
            "-c",
            "import sys, xml.etree.ElementTree as ET; r = ET.parse(sys.argv[1]).getroot(); print(r.tag.split('}')[-1], len(list(r.iter())))",
        ])
        .arg(path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()));
    assert!(
        out.status.success(),
        "python could not parse {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

#[test]
fn write_all_writes_every_file_and_the_xml_ones_parse() {
    let pl = plan_for(Platform::C);
    let dir = out_dir("write_all_c");
    let written = export::write_all(&pl, &dir).unwrap();
    assert_eq!(written.len(), 12);
    let drone = export::read_drone(&dir).unwrap();
    assert_eq!(
        drone,
        pl.drone(),
        "drone.json reads back to the plan's drone"
    );
    for p in &written {
        assert!(
            std::fs::metadata(p).unwrap().len() > 0,
            "{} empty",
            p.display()
        );
    }
    let model = dir.join(gazebo::model_name(&pl));
    ign_check(&model.join("model.sdf"));
    assert!(python_parses_xml(&model.join("tuning.launch")).starts_with("launch "));
    assert!(python_parses_xml(&model.join("model.config")).starts_with("model "));
    let svg_summary = python_parses_xml(&dir.join("top_view.svg"));
    assert!(svg_summary.starts_with("svg "), "{svg_summary}");
}

#[test]
fn the_svg_shows_each_disc_coloured_by_spin_and_the_free_spaces() {
    let pl = plan_for(Platform::C);
    let s = svg::top_view(&pl);
    assert_eq!(s.matches("<circle").count(), 6);
    assert_eq!(
        s.matches("fill=\"#2ca02c\"").count(),
        3,
        "three green CW discs"
    );
    assert_eq!(
        s.matches("fill=\"#17becf\"").count(),
        3,
        "three cyan CCW discs"
    );
    // Two per long side: between and at both ends, 3 spaces per long edge; one per short side:
    // 2 spaces per short edge; total 10 dimensioned spaces.
    assert_eq!(s.matches(" cm</text>").count(), 10);
}

#[test]
fn plan_json_holds_every_number_and_assembly_names_edge_corner_spin_and_belt() {
    let pl = plan_for(Platform::C);
    let v: serde_json::Value = serde_json::from_str(&text::plan_json(&pl).unwrap()).unwrap();
    assert_eq!(v["modules"], 6);
    assert!((v["e_h"].as_f64().unwrap() - pl.e_h).abs() < 1e-12);
    assert_eq!(v["motors"].as_array().unwrap().len(), 6);
    assert_eq!(
        v["candidates"].as_array().unwrap().len(),
        pl.candidates.len()
    );
    for key in [
        "s_l_m",
        "score",
        "thrust_margin",
        "inertia_kg_m2",
        "cog_from_imu_m",
        "r_inertia",
    ] {
        assert!(!v[key].is_null(), "plan.json lacks {key}");
    }
    assert!(v["motors"][0]["hover_throttle"].as_f64().unwrap() > 0.5);
    let a = text::assembly(&pl);
    for m in &pl.layout.modules {
        let line = a
            .lines()
            .find(|l| {
                l.trim_start()
                    .starts_with(&format!("motor {:>2}:", m.motor))
            })
            .unwrap_or_else(|| panic!("no line for motor {}", m.motor));
        assert!(
            line.contains(m.edge.name()) && line.contains(m.corner.name()),
            "{line}"
        );
        assert!(line.contains(&format!("belt {}", m.belt)), "{line}");
        assert!(
            line.contains(&format!("{:.3} m", m.distance_from_corner_m)),
            "{line}"
        );
    }
}

#[test]
fn a_turned_parcel_s_files_fly_along_its_longer_side() {
    let c = Catalog::default_catalog().unwrap();
    let pl = plan(
        &Parcel::uniform(0.25, 1.0, 0.08, 0.42),
        &c,
        &PlanSettings::default(),
    )
    .unwrap();
    assert!(pl.parcel.turned);
    assert!(text::assembly(&pl).contains("entered wider than long"));
    let max_x = pl
        .layout
        .modules
        .iter()
        .fold(0.0f64, |a, m| a.max(m.hub_m.x.abs()));
    assert!(max_x > 0.5, "x runs along the 1 m side");
}

/// Interop: Python reads the geometry file with its own TOML parser, builds the effectiveness
/// matrix from PX4's documented formula, takes numpy's pseudo-inverse and applies PX4's
/// normalisation; the table must match the header we wrote, for layouts of 6, 8 and 10 rotors.
#[test]
fn numpy_s_pseudo_inverse_of_the_geometry_file_gives_the_mixer_we_wrote() {
    const SCRIPT: &str = r#"
import sys, tomllib, numpy as np
g = tomllib.load(open(sys.argv[1], 'rb'))
d = g['rotor_default']
cols = []
for r in g['rotors']:
    p = np.array(r['position']); a = np.array(r.get('axis', d['axis'])); a = a / np.linalg.norm(a)
    s = 1.0 if r['direction'] == 'CCW' else -1.0
    ct, cm = r.get('Ct', d['Ct']), r.get('Cm', d['Cm'])
    cols.append(np.concatenate([ct * np.cross(p, a) - cm * a * s, ct * a]))
B = np.linalg.pinv(np.array(cols).T)
n = B.shape[0]
norms = np.linalg.norm(B, axis=0); mx = np.abs(B).max(axis=0)
sc = [max(norms[0], norms[1]) / np.sqrt(n / 2.0)] * 2 + [mx[2]] + [max(mx[3], mx[4])] * 2
sc.append(-B[:, 5].sum() / np.count_nonzero(B[:, 5]))
sc = np.array(sc); sc[np.abs(sc) < 1e-3] = 1.0
P = B / sc
for row in P:
    print(row[0], row[1], row[2], -row[5])
"#;
    let c = Catalog::default_catalog().unwrap();
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    for (parcel, limit) in [
        (Platform::C.parcel(), 8),
        (Parcel::uniform(1.0, 0.25, 0.08, 1.2), 8),
        (Parcel::uniform(1.0, 0.5, 0.1, 1.5), 12),
    ] {
        let s = PlanSettings {
            rotor_limit: limit,
            ..PlanSettings::default()
        };
        let pl = plan(&parcel, &c, &s).unwrap();
        let dir = out_dir(&format!("numpy_mix_{}", pl.modules()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("parcel_drone.toml");
        std::fs::write(&path, px4::geometry_toml(&pl)).unwrap();
        let out = Command::new(&python)
            .args(["-c", SCRIPT])
            .arg(&path)
            .output()
            .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let numpy: Vec<Vec<f64>> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
            .collect();
        let ours = px4::plan_mix(&pl).unwrap().table();
        assert_eq!(numpy.len(), pl.modules());
        for (a, b) in numpy.iter().zip(&ours) {
            for k in 0..4 {
                // The geometry file carries 6 decimals, so agreement is to about 1e-5.
                assert!((a[k] - b[k]).abs() < 1e-4, "numpy {a:?} vs ours {b:?}");
            }
        }
    }
}
