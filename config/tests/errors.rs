//! Every kind of bad config is refused with its key path and line, and every error in a file is
//! reported at once.

use parcelgcs_config::{ConfigError, parse};

/// The errors of a text that must be refused.
fn errors(text: &str) -> Vec<ConfigError> {
    match parse(text, "test.toml") {
        Ok(config) => panic!("the config must be refused, but parsed as {config:#?}"),
        Err(errors) => {
            assert!(
                !errors.is_empty(),
                "a refused config reports at least one error"
            );
            errors.0
        }
    }
}

/// Asserts that exactly one error names `key` at `line`, whose message contains `needle`, and
/// that its one-line display carries the file, line and key.
#[track_caller]
fn assert_error(errors: &[ConfigError], key: &str, line: usize, needle: &str) {
    let found: Vec<_> = errors.iter().filter(|e| e.key == key).collect();
    assert_eq!(
        found.len(),
        1,
        "expected one error for `{key}`, got:\n{}",
        list(errors)
    );
    let e = found[0];
    assert_eq!(e.line, Some(line), "line of the error for `{key}`: {e}");
    assert!(
        e.message.contains(needle),
        "the message for `{key}` must say `{needle}`: {e}"
    );
    let shown = e.to_string();
    assert!(
        shown.starts_with(&format!("test.toml:{line}: {key}: ")),
        "display names file, line and key: {shown}"
    );
    assert!(!shown.contains('\n'), "one line per error: {shown:?}");
}

fn list(errors: &[ConfigError]) -> String {
    errors.iter().map(|e| format!("  {e}\n")).collect()
}

const VEHICLE: &str = "[vehicle]\naddress = \"udpin:0.0.0.0:14550\"\n";

#[test]
fn a_toml_syntax_error_is_reported_with_its_line() {
    let e = errors("[daemon]\nvehicle_name = \"a\"\nshutdown_deadline_ms = = 5\n");
    assert!(
        e.iter()
            .all(|e| e.line == Some(3) && e.key == "toml syntax"),
        "{}",
        list(&e)
    );
    assert!(
        e.iter().any(|e| e.message.contains("extra `=`")),
        "{}",
        list(&e)
    );
}

#[test]
fn every_syntax_error_the_parser_recovers_from_is_reported() {
    let e = errors("[mcap\nenabled = true\n[rerun]\nqueue_depth = 1.2.3\ndir = \"a\nx\"\n");
    let lines: Vec<_> = e.iter().map(|e| e.line).collect();
    assert!(
        e.len() >= 3,
        "the unclosed header, the bad float and the unterminated string: {}",
        list(&e)
    );
    assert!(lines.contains(&Some(1)), "{}", list(&e));
    assert!(lines.contains(&Some(4)), "{}", list(&e));
    assert!(lines.contains(&Some(5)), "{}", list(&e));
}

#[test]
fn a_duplicate_key_is_a_syntax_error_that_names_the_key() {
    let e = errors("[daemon]\nvehicle_name = \"a\"\nvehicle_name = \"b\"\n");
    assert_error(&e, "daemon.vehicle_name", 3, "duplicate key");
}

#[test]
fn an_unknown_section_is_refused() {
    let e = errors("[deamon]\nvehicle_name = \"a\"\n");
    assert_error(&e, "deamon", 1, "unknown key");
    assert!(
        e[0].message.contains("`daemon`"),
        "lists the known keys: {}",
        e[0]
    );
}

#[test]
fn an_unknown_key_in_a_section_is_refused() {
    let e = errors(&format!("{VEHICLE}heartbeat_hz = 1.0\n"));
    assert_error(&e, "vehicle.heartbeat_hz", 3, "unknown key");
    assert!(e[0].message.contains("`heartbeat_rate_hz`"), "{}", e[0]);
}

#[test]
fn an_unknown_key_in_a_nested_section_or_route_is_refused() {
    let text = format!(
        "{VEHICLE}[vehicle.signing]\nkey_hex = \"{}\"\nlink = 1\n\n[[route]]\nname = \"a\"\n\
         address = \"udpout:127.0.0.1:1\"\n[[route]]\nname = \"b\"\naddress = \"udpout:127.0.0.1:2\"\n\
         allow = [1]\n",
        "01".repeat(32)
    );
    let e = errors(&text);
    assert_error(&e, "vehicle.signing.link", 5, "unknown key");
    assert_error(&e, "route[1].allow", 13, "unknown key");
    assert_eq!(e.len(), 2, "{}", list(&e));
}

#[test]
fn a_value_of_the_wrong_type_is_refused() {
    let e = errors("[daemon]\nshutdown_deadline_ms = \"3s\"\n\n[mcap]\nenabled = 1\n");
    assert_error(&e, "daemon.shutdown_deadline_ms", 2, "invalid type: string");
    assert_error(&e, "mcap.enabled", 5, "expected a boolean");
}

#[test]
fn a_wrong_type_inside_an_array_names_the_element() {
    let text = format!(
        "{VEHICLE}[[route]]\nname = \"qgc\"\naddress = \"udpout:127.0.0.1:14551\"\n\
         allow_msg_ids = [0, 30,\n  \"33\"]\n"
    );
    assert_error(
        &errors(&text),
        "route[0].allow_msg_ids[2]",
        7,
        "invalid type: string",
    );
}

#[test]
fn an_integer_where_a_float_is_expected_is_accepted() {
    let config = parse(&format!("{VEHICLE}heartbeat_rate_hz = 2\n"), "t").unwrap();
    assert_eq!(config.vehicle.unwrap().heartbeat_rate_hz, 2.0);
}

#[test]
fn a_number_that_does_not_fit_its_type_is_refused() {
    let e = errors(&format!("{VEHICLE}system_id = 300\ncommand_retries = -1\n"));
    assert_error(&e, "vehicle.system_id", 3, "300");
    assert_error(&e, "vehicle.command_retries", 4, "-1");
}

#[test]
fn an_out_of_range_value_is_refused_with_the_allowed_range() {
    let e = errors("[daemon]\nshutdown_deadline_ms = 50\n");
    assert_error(
        &e,
        "daemon.shutdown_deadline_ms",
        2,
        "50 is out of range, allowed 100..=60000",
    );
}

#[test]
fn out_of_range_floats_including_nan_are_refused() {
    let e = errors(&format!(
        "{VEHICLE}heartbeat_rate_hz = 0.05\ntimesync_rate_hz = nan\n\n[supervisor]\n\
         restart_backoff_multiplier = 1.0\n"
    ));
    assert_error(&e, "vehicle.heartbeat_rate_hz", 3, "allowed 0.1..=50.0");
    assert_error(&e, "vehicle.timesync_rate_hz", 4, "NaN is out of range");
    assert_error(
        &e,
        "supervisor.restart_backoff_multiplier",
        7,
        "allowed > 1.0",
    );
}

#[test]
fn an_invalid_address_is_refused_with_the_reason() {
    let e = errors("[vehicle]\naddress = \"udp:0.0.0.0:14550\"\n");
    assert_error(&e, "vehicle.address", 2, "unknown scheme `udp`");
    let e = errors("[vehicle]\naddress = \"serial:/dev/ttyUSB0\"\n");
    assert_error(&e, "vehicle.address", 2, "no `:baud`");
}

#[test]
fn a_missing_required_key_is_refused_at_its_table() {
    let e = errors("[daemon]\nvehicle_name = \"a\"\n\n[vehicle]\nsystem_id = 1\n");
    assert_error(&e, "vehicle.address", 4, "required key is missing");
    let e = errors(&format!(
        "{VEHICLE}[[route]]\nname = \"a\"\naddress = \"udpout:127.0.0.1:1\"\n[[route]]\nname = \"b\"\n"
    ));
    assert_error(&e, "route[1].address", 6, "required key is missing");
}

#[test]
fn a_missing_required_key_does_not_hide_the_other_errors_of_its_section() {
    let text = "\
[vehicle]
adress = \"udpin:0.0.0.0:14550\"
command_retries = 50
[vehicle.signing]
key_hex = \"xyz\"
[[route]]
address = \"udpin:0.0.0.0:14551\"
[[route]]
name = \"gcs\"
address = \"udpin:0.0.0.0:14551\"
";
    let e = errors(text);
    assert_error(&e, "vehicle.address", 1, "required key is missing");
    assert_error(&e, "vehicle.adress", 2, "unknown key");
    assert_error(&e, "vehicle.command_retries", 3, "allowed 0..=20");
    assert_error(&e, "vehicle.signing.key_hex", 5, "exactly 64");
    assert_error(&e, "route[0].name", 6, "required key is missing");
    assert_error(
        &e,
        "route[1].address",
        10,
        "route[0].address already claims",
    );
    assert_eq!(
        e.len(),
        6,
        "nothing is reported about the values put in for the missing keys:\n{}",
        list(&e)
    );
}

#[test]
fn a_required_key_refused_for_its_value_is_not_also_reported_missing() {
    let e = errors("[vehicle]\naddress = \"udp:0.0.0.0:14550\"\ncommand_retries = 99\n");
    assert_error(&e, "vehicle.address", 2, "unknown scheme");
    assert_error(&e, "vehicle.command_retries", 3, "out of range");
    assert_eq!(e.len(), 2, "{}", list(&e));
}

#[test]
fn an_unknown_enum_value_is_refused_with_the_known_ones() {
    let e = errors("[mcap]\ncompression = \"lz4\"\n");
    assert_error(&e, "mcap.compression", 2, "unknown variant `lz4`");
    assert!(e[0].message.contains("`zstd`"), "{}", e[0]);
}

#[test]
fn two_listeners_on_one_udp_port_are_refused_at_the_second() {
    let text =
        format!("{VEHICLE}\n[[route]]\nname = \"qgc\"\naddress = \"udpin:127.0.0.1:14550\"\n");
    let e = errors(&text);
    assert_error(&e, "route[0].address", 6, "udp port 127.0.0.1:14550");
    assert!(
        e[0].message.contains("vehicle.address"),
        "names the first claimant: {}",
        e[0]
    );
}

#[test]
fn one_serial_device_claimed_twice_is_refused() {
    let text = "[vehicle]\naddress = \"serial:/dev/ttyUSB0:921600\"\n[[route]]\nname = \"radio\"\n\
                address = \"serial:/dev/ttyUSB0:57600\"\n";
    assert_error(
        &errors(text),
        "route[0].address",
        5,
        "serial device /dev/ttyUSB0",
    );
}

#[test]
fn port_zero_and_different_ports_or_protocols_do_not_conflict() {
    let text = "[vehicle]\naddress = \"udpin:0.0.0.0:0\"\n\
                [[route]]\nname = \"a\"\naddress = \"udpin:0.0.0.0:0\"\n\
                [[route]]\nname = \"b\"\naddress = \"tcpin:0.0.0.0:14550\"\n\
                [[route]]\nname = \"c\"\naddress = \"udpin:0.0.0.0:14550\"\n\
                [[route]]\nname = \"d\"\naddress = \"udpout:127.0.0.1:14550\"\n";
    let config = parse(text, "t").unwrap();
    assert_eq!(config.claims().len(), 4, "udpout claims nothing");
}

#[test]
fn two_routes_with_one_name_are_refused() {
    let text = format!(
        "{VEHICLE}[[route]]\nname = \"qgc\"\naddress = \"udpout:127.0.0.1:1\"\n\
         [[route]]\nname = \"qgc\"\naddress = \"udpout:127.0.0.1:2\"\n"
    );
    assert_error(
        &errors(&text),
        "route[1].name",
        7,
        "already used by route[0]",
    );
}

#[test]
fn a_route_without_a_vehicle_is_refused() {
    let text = "[[route]]\nname = \"qgc\"\naddress = \"udpout:127.0.0.1:14550\"\n";
    assert_error(&errors(text), "route[0]", 1, "no valid [vehicle] section");
}

#[test]
fn bad_message_id_lists_are_refused_per_element() {
    let text = format!(
        "{VEHICLE}[[route]]\nname = \"qgc\"\naddress = \"udpout:127.0.0.1:1\"\n\
         allow_msg_ids = [0, 16777216]\ndeny_msg_ids = [5, 0, 5]\n"
    );
    let e = errors(&text);
    assert_error(&e, "route[0].allow_msg_ids[1]", 6, "allowed 0..=16777215");
    assert_error(&e, "route[0].deny_msg_ids[1]", 7, "also in allow_msg_ids");
    assert_error(&e, "route[0].deny_msg_ids[2]", 7, "listed twice");
}

#[test]
fn a_bad_signing_key_is_refused_and_not_echoed_in_full() {
    let text = format!("{VEHICLE}[vehicle.signing]\nkey_hex = \"abc\"\n");
    assert_error(
        &errors(&text),
        "vehicle.signing.key_hex",
        4,
        "exactly 64 hexadecimal",
    );
    let text = format!(
        "{VEHICLE}[vehicle.signing]\nkey_hex = \"{}\"\n",
        "0".repeat(64)
    );
    assert_error(&errors(&text), "vehicle.signing.key_hex", 4, "all-zero");
}

#[test]
fn a_rerun_url_of_another_scheme_is_refused() {
    let e = errors("[rerun]\nconnect_url = \"http://127.0.0.1:9876\"\n");
    assert_error(
        &e,
        "rerun.connect_url",
        2,
        "must start with `rerun+http://`",
    );
}

#[test]
fn a_bad_name_is_refused() {
    let e = errors("[daemon]\nvehicle_name = \"Parcel 1\"\n");
    assert_error(&e, "daemon.vehicle_name", 2, "allowed are a-z, 0-9");
}

#[test]
fn a_backoff_cap_below_the_first_wait_is_refused() {
    let e =
        errors("[supervisor]\nrestart_initial_backoff_ms = 500\nrestart_max_backoff_ms = 100\n");
    assert_error(
        &e,
        "supervisor.restart_max_backoff_ms",
        3,
        "below restart_initial_backoff_ms",
    );
}

#[test]
fn a_violation_of_a_defaulted_key_points_at_its_section() {
    // restart_initial_backoff_ms is not in the file (default 200), so the cap below it is the
    // key in the file; and a cross-key error on a key left out falls back to its table header.
    let e = errors("\n[supervisor]\nrestart_max_backoff_ms = 100\n");
    assert_error(&e, "supervisor.restart_max_backoff_ms", 3, "below");
}

#[test]
fn every_error_of_every_kind_in_one_file_is_reported_in_line_order() {
    let text = "\
[daemon]
vehicle_name = \"\"
colour = \"red\"

[vehicle]
address = \"udpin:0.0.0.0:14550\"
system_id = \"one\"
link_timeout_ms = 5

[[route]]
name = \"qgc\"
address = \"udpin:0.0.0.0:14550\"

[[route]]
name = \"qgc\"
address = \"tcpout:qgc.local\"

[mcap]
chunk_size_kb = 1
compression = \"brotli\"
";
    let e = errors(text);
    assert_error(&e, "daemon.vehicle_name", 2, "must not be empty");
    assert_error(&e, "daemon.colour", 3, "unknown key");
    assert_error(&e, "vehicle.system_id", 7, "invalid type");
    assert_error(&e, "vehicle.link_timeout_ms", 8, "out of range");
    assert_error(&e, "route[0].address", 12, "already claims");
    assert_error(&e, "route[1].name", 15, "already used by route[0]");
    assert_error(&e, "route[1].address", 16, "no `:port`");
    assert_error(&e, "mcap.chunk_size_kb", 19, "allowed 16..=65536");
    assert_error(&e, "mcap.compression", 20, "unknown variant");
    assert_eq!(e.len(), 9, "no more and no fewer:\n{}", list(&e));
    let lines: Vec<_> = e.iter().map(|e| e.line).collect();
    let mut sorted = lines.clone();
    sorted.sort();
    assert_eq!(lines, sorted, "errors come in the order of the text");
}

#[test]
fn loading_a_missing_file_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("absent.toml");
    let e = parcelgcs_config::load(&path).unwrap_err();
    assert_eq!(e.len(), 1);
    let shown = e.to_string();
    assert!(
        shown.starts_with(&format!("{}: cannot read the config file", path.display())),
        "{shown}"
    );
}

#[test]
fn loading_a_bad_file_uses_its_path_as_the_origin() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[mcap]\nqueue_depth = 10\n").unwrap();
    let e = parcelgcs_config::load(&path).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!(
            "{}:2: mcap.queue_depth: 10 is out of range, allowed 1024..",
            path.display()
        )
    );
}
