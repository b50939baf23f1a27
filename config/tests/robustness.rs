//! Any text gives a config or errors, never a panic, and the errors always say where they are.

// Helpers outside #[test] fns are not covered by clippy.toml's test allowance.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use parcelgcs_config::{ConfigErrors, parse};
use proptest::prelude::*;

const SITL: &str = include_str!("../examples/sitl.toml");

/// Every error is placed within the text and has something to say.
fn check_errors(text: &str, errors: &ConfigErrors) {
    let lines = text.lines().count() + 1;
    assert!(!errors.is_empty(), "a refusal reports something");
    for e in errors {
        assert!(!e.message.is_empty(), "{e}");
        if let Some(line) = e.line {
            assert!(line >= 1 && line <= lines, "line {line} of {lines}: {e}");
        }
        assert!(!e.to_string().contains('\n'), "one line per error: {e:?}");
    }
}

proptest! {
    // A fixed seed: the same 512 cases every run, so a failure reproduces and CI is stable.
    #![proptest_config(ProptestConfig {
        cases: 512,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x7061_7263_656c),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn arbitrary_text_never_panics(text in ".{0,300}") {
        if let Err(errors) = parse(&text, "fuzz") {
            check_errors(&text, &errors);
        }
    }

    #[test]
    fn a_damaged_example_never_panics(
        at in 0usize..SITL.len(),
        len in 0usize..40,
        insert in "[ -~\n]{0,20}",
    ) {
        // Damage on char boundaries: the example is ASCII except for a few dashes in comments.
        let start = (0..=at).rev().find(|i| SITL.is_char_boundary(*i)).unwrap_or(0);
        let end = (start + len..=SITL.len()).find(|i| SITL.is_char_boundary(*i)).unwrap_or(SITL.len());
        let text = format!("{}{}{}", &SITL[..start], insert, &SITL[end..]);
        if let Err(errors) = parse(&text, "damaged") {
            check_errors(&text, &errors);
        }
    }
}

#[test]
fn a_file_of_very_many_errors_stops_after_one_hundred() {
    let text: String = (0..150).map(|i| format!("unknown_{i} = 1\n")).collect();
    let errors = parse(&text, "many").unwrap_err();
    assert_eq!(errors.len(), 101, "100 errors and the note that it stopped");
    assert!(
        errors
            .iter()
            .any(|e| e.message == "stopped after 100 errors"),
        "{errors}"
    );
}
