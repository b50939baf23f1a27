//! The small vocabulary that every section's `validate` fn is written in.
//!
//! A section validates itself against a [`Scope`]: the key path of the section in the file and
//! the list that violations go to. `scope.range("queue_depth", v, 1024..)` is the whole of a
//! range check, and the message it writes names the allowed range the same way
//! `docs/config.md` does (`100..=60000`, `1..`), which the reference test relies on.

use std::fmt::{Debug, Display};
use std::ops::{RangeFrom, RangeInclusive};

use crate::address::Resource;
use crate::error::Violation;

/// A section's place in the file, collecting what is wrong with it.
#[derive(Debug)]
pub(crate) struct Scope<'a> {
    path: String,
    out: &'a mut Vec<Violation>,
}

impl<'a> Scope<'a> {
    pub(crate) fn new(path: impl Into<String>, out: &'a mut Vec<Violation>) -> Self {
        Scope {
            path: path.into(),
            out,
        }
    }

    /// The key path of a field of this section.
    pub(crate) fn key(&self, field: &str) -> String {
        if self.path.is_empty() {
            field.to_owned()
        } else {
            format!("{}.{field}", self.path)
        }
    }

    /// A nested section, e.g. `vehicle.signing`.
    pub(crate) fn child(&mut self, field: &str) -> Scope<'_> {
        Scope {
            path: self.key(field),
            out: self.out,
        }
    }

    /// An element of an array of sections, e.g. `route[2]`.
    pub(crate) fn element(&mut self, field: &str, index: usize) -> Scope<'_> {
        Scope {
            path: format!("{}[{index}]", self.key(field)),
            out: self.out,
        }
    }

    /// Records that `field` is wrong; an empty field means the section itself.
    pub(crate) fn fail(&mut self, field: &str, message: impl Into<String>) {
        let key = if field.is_empty() {
            self.path.clone()
        } else {
            self.key(field)
        };
        self.out.push(Violation {
            key,
            message: message.into(),
        });
    }

    /// Checks that `value` lies in `allowed`.
    pub(crate) fn range<T: Allowed<V>, V: Copy + Debug>(
        &mut self,
        field: &str,
        value: V,
        allowed: T,
    ) {
        if !allowed.allows(value) {
            self.fail(
                field,
                format!(
                    "{} is out of range, allowed {}",
                    Shown(value),
                    allowed.describe()
                ),
            );
        }
    }
}

/// Numbers print as TOML would write them: floats always with a point (`2.0`, not `2`).
struct Shown<V>(V);

impl<V: Debug> Display for Shown<V> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.0)
    }
}

/// A set of allowed values that can say what it is.
pub(crate) trait Allowed<V> {
    fn allows(&self, value: V) -> bool;
    fn describe(&self) -> String;
}

impl<V: PartialOrd + Debug + Copy> Allowed<V> for RangeInclusive<V> {
    fn allows(&self, value: V) -> bool {
        // `contains` is false for NaN, so `nan` and `inf` in the file are refused too.
        self.contains(&value)
    }
    fn describe(&self) -> String {
        format!("{}..={}", Shown(*self.start()), Shown(*self.end()))
    }
}

impl<V: PartialOrd + Debug + Copy> Allowed<V> for RangeFrom<V> {
    fn allows(&self, value: V) -> bool {
        self.contains(&value)
    }
    fn describe(&self) -> String {
        format!("{}..", Shown(self.start))
    }
}

/// Strictly greater than a float bound, and finite (`> 1.0`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Above(pub f64);

impl Allowed<f64> for Above {
    fn allows(&self, value: f64) -> bool {
        value > self.0 && value.is_finite()
    }
    fn describe(&self) -> String {
        format!("> {}", Shown(self.0))
    }
}

/// An exclusive resource and the key that claims it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Claim {
    /// The key whose value claims the resource, e.g. `route[0].address`.
    pub key: String,
    /// The value as written, e.g. `udpin:0.0.0.0:14550`.
    pub value: String,
    /// What is claimed.
    pub resource: Resource,
}

/// Names: lowercase ASCII letters, digits, `_` and `-`, 1 to 64 characters. They end up in
/// file names, log fields and (later) Zenoh key expressions, where anything else needs quoting.
pub(crate) fn check_name(scope: &mut Scope<'_>, field: &str, name: &str) {
    const MAX_NAME_LEN: usize = 64;
    if name.is_empty() {
        scope.fail(field, "must not be empty");
    } else if name.len() > MAX_NAME_LEN {
        scope.fail(
            field,
            format!(
                "is {} characters long, at most {MAX_NAME_LEN} allowed",
                name.len()
            ),
        );
    } else if let Some(bad) = name
        .chars()
        .find(|c| !(c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '_' || *c == '-'))
    {
        scope.fail(
            field,
            format!("`{name}` contains {bad:?}, allowed are a-z, 0-9, `_` and `-`"),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_describe_themselves_as_the_reference_writes_them() {
        assert_eq!((100u64..=60000).describe(), "100..=60000");
        assert_eq!((1u64..).describe(), "1..");
        assert_eq!((0.1f64..=50.0).describe(), "0.1..=50.0");
        assert_eq!(Above(1.0).describe(), "> 1.0");
    }

    #[test]
    fn float_ranges_refuse_nan_and_infinity() {
        assert!(!(0.0f64..=50.0).allows(f64::NAN));
        assert!(!Above(1.0).allows(f64::INFINITY));
        assert!(!Above(1.0).allows(f64::NAN));
        assert!(Above(1.0).allows(1.5));
        assert!(!Above(1.0).allows(1.0));
    }

    #[test]
    fn a_range_violation_names_the_key_the_value_and_the_range() {
        let mut out = Vec::new();
        let mut scope = Scope::new("daemon", &mut out);
        scope.range("shutdown_deadline_ms", 50u64, 100..=60000);
        scope.range("shutdown_deadline_ms", 100u64, 100..=60000);
        assert_eq!(
            out,
            vec![Violation {
                key: "daemon.shutdown_deadline_ms".into(),
                message: "50 is out of range, allowed 100..=60000".into()
            }]
        );
    }

    #[test]
    fn names_outside_the_alphabet_are_refused() {
        let mut out = Vec::new();
        let mut scope = Scope::new("daemon", &mut out);
        check_name(&mut scope, "vehicle_name", "parcel-1_a");
        assert!(out.is_empty(), "a valid name passes: {out:?}");
        let mut scope = Scope::new("daemon", &mut out);
        check_name(&mut scope, "vehicle_name", "");
        check_name(&mut scope, "vehicle_name", "Parcel");
        check_name(&mut scope, "vehicle_name", &"a".repeat(65));
        assert_eq!(out.len(), 3, "{out:?}");
        assert!(out[1].message.contains("'P'"), "{}", out[1].message);
    }
}
