//! The config text as parsed, with spans: every error it finds, and the line of any key path.
//!
//! Serde stops at the first error, and an operator fixing a file one error per run is the thing
//! to avoid. So [`Source::deserialize`] recovers: when serde refuses the tree, the span of the
//! error is mapped back to the node it names (the deepest key or array element that contains
//! it), the error is recorded with that node's key path and line, the node is removed from a
//! working copy of the tree, and serde is run again. Each round removes one node, so the loop
//! ends, and the errors found are those serde itself reports, with serde's own messages: unknown
//! key, wrong type, unknown enum variant, value not fitting the type, invalid address, missing
//! required key. A missing required key gets a stand-in value when the caller has one for it (so
//! the typed pass can still check the rest of its table), and otherwise removes its whole table;
//! the other keys of that table were already checked by serde by then, because serde only looks
//! for missing fields after visiting every entry.
//!
//! TOML syntax errors come from the parser's own recovery (`DeTable::parse_recoverable`), all of
//! them at once; when there are any, the deserialization pass does not run, because a tree
//! recovered from broken text would produce follow-on errors that mislead.
//!
//! [`Source::line_of`] maps a key path from the typed `validate()` pass back to its line; a key
//! that is not in the file (a default) falls back to its nearest ancestor that is.

use std::ops::Range;

use serde::de::DeserializeOwned;
use toml::Spanned;
use toml::de::{DeArray, DeTable, DeValue};

use crate::error::ConfigError;

/// The most errors one deserialization reports; then it says it stopped.
pub(crate) const MAX_ERRORS: usize = 100;

/// One step of a key path: a table key or an array index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Seg {
    Key(String),
    Index(usize),
}

/// Renders a key path as the operator reads it: `route[1].name`, `vehicle.signing.key_hex`.
pub(crate) fn render(path: &[Seg]) -> String {
    let mut out = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(k);
            }
            Seg::Index(i) => {
                out.push('[');
                out.push_str(&i.to_string());
                out.push(']');
            }
        }
    }
    out
}

/// Splits a rendered key path back into steps. Our own keys contain no dots or brackets, so the
/// split is exact for every key that `validate()` reports.
fn split(key: &str) -> Vec<Seg> {
    let mut out = Vec::new();
    for part in key.split('.') {
        let (name, mut indices) = match part.find('[') {
            Some(at) => (&part[..at], &part[at..]),
            None => (part, ""),
        };
        if !name.is_empty() {
            out.push(Seg::Key(name.to_owned()));
        }
        while let Some(rest) = indices.strip_prefix('[') {
            let Some((n, tail)) = rest.split_once(']') else {
                break;
            };
            match n.parse() {
                Ok(i) => out.push(Seg::Index(i)),
                Err(_) => break,
            }
            indices = tail;
        }
    }
    out
}

/// A node of the tree, flattened for span look-ups.
struct Node {
    path: Vec<Seg>,
    /// The span of the key for table entries; `None` for array elements.
    key: Option<Range<usize>>,
    value: Range<usize>,
}

fn flatten(table: &DeTable<'_>, prefix: &[Seg], out: &mut Vec<Node>) {
    for (k, v) in table.iter() {
        let mut path = prefix.to_vec();
        path.push(Seg::Key(k.get_ref().to_string()));
        out.push(Node {
            path: path.clone(),
            key: Some(k.span()),
            value: v.span(),
        });
        flatten_value(v.get_ref(), &path, out);
    }
}

fn flatten_value(value: &DeValue<'_>, path: &[Seg], out: &mut Vec<Node>) {
    match value {
        DeValue::Table(t) => flatten(t, path, out),
        DeValue::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                let mut p = path.to_vec();
                p.push(Seg::Index(i));
                out.push(Node {
                    path: p.clone(),
                    key: None,
                    value: item.span(),
                });
                flatten_value(item.get_ref(), &p, out);
            }
        }
        _ => {}
    }
}

fn contains(outer: &Range<usize>, inner: &Range<usize>) -> bool {
    outer.start <= inner.start && inner.end <= outer.end && !outer.is_empty()
}

/// The deepest node whose key or value span contains `span` (smallest value span on a tie).
fn locate(table: &DeTable<'_>, span: &Range<usize>) -> Option<Vec<Seg>> {
    let mut nodes = Vec::new();
    flatten(table, &[], &mut nodes);
    nodes
        .into_iter()
        .filter(|n| contains(&n.value, span) || n.key.as_ref().is_some_and(|k| contains(k, span)))
        .max_by(|a, b| {
            a.path
                .len()
                .cmp(&b.path.len())
                .then_with(|| b.value.len().cmp(&a.value.len()))
        })
        .map(|n| n.path)
}

/// Removes the node at `path`; false when there is none (or the path is empty).
fn remove(table: &mut DeTable<'_>, path: &[Seg]) -> bool {
    match path {
        [Seg::Key(k)] => table.remove(k.as_str()).is_some(),
        [Seg::Key(k), rest @ ..] => match table.get_mut(k.as_str()) {
            Some(v) => remove_in(v.get_mut(), rest),
            None => false,
        },
        _ => false,
    }
}

fn remove_in(value: &mut DeValue<'_>, path: &[Seg]) -> bool {
    match (value, path) {
        (DeValue::Table(t), _) => remove(t, path),
        (DeValue::Array(items), [Seg::Index(i)]) => {
            if *i >= items.len() {
                return false;
            }
            // `DeArray` has no `remove`: rebuild it without the element.
            let mut kept = DeArray::new();
            for (j, item) in items.iter().enumerate() {
                if j != *i {
                    kept.push(item.clone());
                }
            }
            *items = kept;
            true
        }
        (DeValue::Array(items), [Seg::Index(i), rest @ ..]) => match items.get_mut(*i) {
            Some(item) => remove_in(item.get_mut(), rest),
            None => false,
        },
        _ => false,
    }
}

/// Turns serde's wording into the operator's (the key path already names the key); true when
/// the error is a missing required key, which is then appended to `path`.
fn reword(path: &mut Vec<Seg>, message: &str) -> (String, bool) {
    if let Some(rest) = message.strip_prefix("unknown field `")
        && let Some((_, tail)) = rest.split_once('`')
    {
        return (format!("unknown key{tail}"), false);
    }
    if let Some(rest) = message.strip_prefix("missing field `")
        && let Some((field, _)) = rest.split_once('`')
    {
        path.push(Seg::Key(field.to_owned()));
        return ("required key is missing".to_owned(), true);
    }
    (message.to_owned(), false)
}

/// A key path with its array indices blanked, as stand-ins are listed: `route[].name`.
fn pattern(path: &[Seg]) -> String {
    let mut out = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(k);
            }
            Seg::Index(_) => out.push_str("[]"),
        }
    }
    out
}

/// Inserts `key = "value"` into the table at `path`, spanned like that table.
fn insert(table: &mut DeTable<'_>, path: &[Seg], key: &str, value: &str) -> bool {
    fn table_at<'a, 'i>(table: &'a mut DeTable<'i>, path: &[Seg]) -> Option<&'a mut DeTable<'i>> {
        let mut value: Option<&'a mut DeValue<'i>> = None;
        let mut current = Some(table);
        for seg in path {
            let next = match (seg, current.take(), value.take()) {
                (Seg::Key(k), Some(t), _) => t.get_mut(k.as_str())?.get_mut(),
                (Seg::Index(i), _, Some(DeValue::Array(items))) => items.get_mut(*i)?.get_mut(),
                _ => return None,
            };
            match next {
                DeValue::Table(t) => current = Some(t),
                other => value = Some(other),
            }
        }
        current
    }
    // The table's own span, for the line of anything that points at the stand-in.
    let span = match path.split_last() {
        None => 0..0,
        Some(_) => {
            let mut nodes = Vec::new();
            flatten(table, &[], &mut nodes);
            match nodes.into_iter().find(|n| n.path == path) {
                Some(n) => n.value,
                None => return false,
            }
        }
    };
    let Some(target) = table_at(table, path) else {
        return false;
    };
    target.insert(
        Spanned::new(span.clone(), std::borrow::Cow::Owned(key.to_owned())),
        Spanned::new(
            span,
            DeValue::String(std::borrow::Cow::Owned(value.to_owned())),
        ),
    );
    true
}

/// What a recovering deserialization found.
#[derive(Debug)]
pub(crate) struct Recovered<T> {
    /// The value, when the tree could be repaired far enough to build one.
    pub(crate) value: Option<T>,
    /// Every error, placed.
    pub(crate) errors: Vec<ConfigError>,
    /// The keys that stand-ins were put in for; what validate says about them is moot.
    pub(crate) stood_in: Vec<String>,
}

/// A parsed config text: the spanned tree and where it came from.
pub(crate) struct Source<'i> {
    text: &'i str,
    origin: String,
    root: Spanned<DeTable<'i>>,
}

impl std::fmt::Debug for Source<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Source")
            .field("origin", &self.origin)
            .finish_non_exhaustive()
    }
}

impl<'i> Source<'i> {
    /// Parses the TOML syntax; every syntax error the parser recovers from is reported.
    pub(crate) fn parse(text: &'i str, origin: &str) -> Result<Self, Vec<ConfigError>> {
        let (root, errors) = DeTable::parse_recoverable(text);
        let source = Source {
            text,
            origin: origin.to_owned(),
            root,
        };
        if errors.is_empty() {
            return Ok(source);
        }
        let errors = errors
            .iter()
            .map(|e| {
                let span = e.span();
                // Only a span that is exactly a key (a duplicate key, say) names a key path;
                // other syntax errors sit between tokens and name none.
                let key = span
                    .as_ref()
                    .and_then(|s| source.key_at(s))
                    .unwrap_or_else(|| "toml syntax".to_owned());
                ConfigError {
                    origin: source.origin.clone(),
                    key,
                    line: span.map(|s| source.line_at(s.start)),
                    // The parser's messages may span lines; the report is one line per error.
                    message: e.message().lines().collect::<Vec<_>>().join("; "),
                }
            })
            .collect();
        Err(errors)
    }

    /// The key a syntax error's span names. A duplicate key is not in the recovered tree
    /// (the first definition is), so this is the nearest key of the same text before it.
    fn key_at(&self, span: &Range<usize>) -> Option<String> {
        let text = self.text.get(span.clone())?;
        if text.is_empty() {
            return None;
        }
        let mut nodes = Vec::new();
        flatten(self.root.get_ref(), &[], &mut nodes);
        nodes
            .into_iter()
            .filter_map(|n| {
                let k = n.key.clone()?;
                let same =
                    k == *span || (k.end <= span.start && self.text.get(k.clone()) == Some(text));
                same.then_some((k.start, n.path))
            })
            .max_by_key(|(start, _)| *start)
            .map(|(_, path)| render(&path))
    }

    /// The 1-based line of a byte offset.
    fn line_at(&self, offset: usize) -> usize {
        let end = offset.min(self.text.len());
        1 + self.text.as_bytes()[..end]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
    }

    /// Deserializes `T`, recovering past each error. A missing required key whose pattern
    /// (`route[].name`) is in `stand_ins` gets that value put in, so the rest of its table is
    /// still built and validated; any other missing key removes its table.
    pub(crate) fn deserialize<T: DeserializeOwned>(
        &self,
        stand_ins: &[(&str, &str)],
    ) -> Recovered<T> {
        let mut work = self.root.clone();
        let mut errors = Vec::new();
        let mut removed: Vec<Vec<Seg>> = Vec::new();
        let mut stood_in: Vec<Vec<Seg>> = Vec::new();
        let done = |value, errors, stood_in: Vec<Vec<Seg>>| Recovered {
            value,
            errors,
            stood_in: stood_in.iter().map(|p| render(p)).collect(),
        };
        loop {
            if errors.len() >= MAX_ERRORS {
                // Each round re-reads the tree: a file of thousands of bad keys would take
                // quadratic time for a report no one reads to the end.
                errors.push(ConfigError {
                    origin: self.origin.clone(),
                    key: String::new(),
                    line: None,
                    message: format!("stopped after {MAX_ERRORS} errors"),
                });
                return done(None, errors, stood_in);
            }
            let attempt = T::deserialize(toml::de::Deserializer::from(work.clone()));
            let error = match attempt {
                Ok(value) => return done(Some(value), errors, stood_in),
                Err(e) => e,
            };
            let span = error.span();
            let located = span.as_ref().and_then(|s| locate(work.get_ref(), s));
            let Some(node) = located else {
                // An error that names no node (the whole document is of the wrong shape,
                // which TOML's grammar rules out): report it and stop.
                errors.push(ConfigError {
                    origin: self.origin.clone(),
                    key: String::new(),
                    line: span.map(|s| self.line_at(s.start)),
                    message: error.message().to_owned(),
                });
                return done(None, errors, stood_in);
            };
            let mut key = node.clone();
            let (message, missing) = reword(&mut key, error.message());
            // A required key that was removed for being wrong is then missing too; its first
            // error is the one that says what is wrong with it.
            if !removed.contains(&key) {
                errors.push(ConfigError {
                    origin: self.origin.clone(),
                    key: render(&key),
                    line: span.map(|s| self.line_at(s.start)),
                    message,
                });
            }
            if missing && !stood_in.contains(&key) {
                let wanted = pattern(&key);
                let stand_in = stand_ins.iter().find(|(p, _)| *p == wanted);
                if let (Some((_, value)), Some(Seg::Key(field))) = (stand_in, key.last())
                    && insert(work.get_mut(), &node, field, value)
                {
                    stood_in.push(key);
                    continue;
                }
            }
            if !remove(work.get_mut(), &node) {
                return done(None, errors, stood_in);
            }
            removed.push(node);
        }
    }

    /// The line of a key path, or of its nearest ancestor present in the file.
    pub(crate) fn line_of(&self, key: &str) -> Option<usize> {
        let path = split(key);
        let mut best = None;
        let mut value: Option<&DeValue<'_>> = None;
        let mut table = Some(self.root.get_ref());
        for seg in &path {
            let found = match (seg, table, value) {
                (Seg::Key(k), Some(t), _) => t
                    .get_key_value(k.as_str())
                    .map(|(key, v)| (key.span(), v.get_ref())),
                (Seg::Index(i), _, Some(DeValue::Array(items))) => {
                    items.get(*i).map(|v| (v.span(), v.get_ref()))
                }
                _ => None,
            };
            let Some((span, v)) = found else { break };
            best = Some(self.line_at(span.start));
            value = Some(v);
            table = match v {
                DeValue::Table(t) => Some(t),
                _ => None,
            };
        }
        best
    }

    pub(crate) fn origin(&self) -> &str {
        &self.origin
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_paths_render_and_split_back() {
        let path = vec![
            Seg::Key("route".into()),
            Seg::Index(1),
            Seg::Key("allow_msg_ids".into()),
            Seg::Index(0),
        ];
        assert_eq!(render(&path), "route[1].allow_msg_ids[0]");
        assert_eq!(split("route[1].allow_msg_ids[0]"), path);
        assert_eq!(split("vehicle.signing.key_hex").len(), 3);
    }

    #[test]
    fn the_line_of_a_key_is_found_through_tables_and_arrays_of_tables() {
        let text = "[daemon]\nvehicle_name = \"a\"\n\n[[route]]\nname = \"x\"\n[[route]]\nname = \"y\"\nallow_msg_ids = [\n 1,\n 2,\n]\n";
        let source = Source::parse(text, "t").unwrap();
        assert_eq!(source.line_of("daemon.vehicle_name"), Some(2));
        assert_eq!(source.line_of("route[1].name"), Some(7));
        assert_eq!(source.line_of("route[1].allow_msg_ids[1]"), Some(10));
        assert_eq!(
            source.line_of("daemon.shutdown_deadline_ms"),
            Some(1),
            "a key not in the file falls back to its table's header"
        );
        assert_eq!(
            source.line_of("mcap.dir"),
            None,
            "nothing of mcap is in the file"
        );
    }

    #[test]
    fn removing_an_array_element_keeps_the_others() {
        let text = "a = [1, 2, 3]\n";
        let source = Source::parse(text, "t").unwrap();
        let mut work = source.root.clone();
        assert!(remove(
            work.get_mut(),
            &[Seg::Key("a".into()), Seg::Index(1)]
        ));
        #[derive(serde::Deserialize)]
        struct A {
            a: Vec<i64>,
        }
        let left: A = serde::Deserialize::deserialize(toml::de::Deserializer::from(work)).unwrap();
        assert_eq!(left.a, vec![1, 3]);
    }
}
