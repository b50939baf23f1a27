//! `[[route]]`: GCS endpoints that share the vehicle link, as mavlink-router does.
//!
//! Every message from the vehicle goes out to each route, and every message from a route goes to
//! the vehicle, filtered per route by message id: `allow_msg_ids` (empty = all) then
//! `deny_msg_ids`. Names must be unique among routes; that check is in `Config::validate`,
//! since one route cannot see the others.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use crate::address::MavAddress;
use crate::check::{Scope, check_name};

/// MAVLink 2 message ids are 24 bits wide (the `msgid` field of the v2 frame header).
pub const MAX_MSG_ID: u32 = 0x00FF_FFFF;

/// One `[[route]]` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouteConfig {
    /// Name of the endpoint in logs and events: a-z, 0-9, `_`, `-`; unique among routes.
    pub name: String,
    /// Where the endpoint is, e.g. `udpout:127.0.0.1:14550` for QGroundControl.
    pub address: MavAddress,
    /// Message ids forwarded in both directions; empty forwards all.
    #[serde(default)]
    pub allow_msg_ids: Vec<u32>,
    /// Message ids never forwarded, applied after `allow_msg_ids`.
    #[serde(default)]
    pub deny_msg_ids: Vec<u32>,
}

impl RouteConfig {
    /// Whether a message with this id passes the route's filters.
    pub fn forwards(&self, msg_id: u32) -> bool {
        (self.allow_msg_ids.is_empty() || self.allow_msg_ids.contains(&msg_id))
            && !self.deny_msg_ids.contains(&msg_id)
    }

    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        check_name(scope, "name", &self.name);
        for (field, ids) in [
            ("allow_msg_ids", &self.allow_msg_ids),
            ("deny_msg_ids", &self.deny_msg_ids),
        ] {
            let mut seen = BTreeSet::new();
            for (i, id) in ids.iter().enumerate() {
                let key = format!("{field}[{i}]");
                if *id > MAX_MSG_ID {
                    scope.fail(
                        &key,
                        format!(
                            "{id} is out of range, allowed 0..={MAX_MSG_ID} (24-bit MAVLink 2 ids)"
                        ),
                    );
                }
                if !seen.insert(*id) {
                    scope.fail(&key, format!("message id {id} is listed twice"));
                }
            }
        }
        // An id in both lists would be allowed and denied at once; say which one wins by
        // refusing the file instead of picking silently.
        for (i, id) in self.deny_msg_ids.iter().enumerate() {
            if self.allow_msg_ids.contains(id) {
                scope.fail(
                    &format!("deny_msg_ids[{i}]"),
                    format!("message id {id} is also in allow_msg_ids"),
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn route(allow: &[u32], deny: &[u32]) -> RouteConfig {
        RouteConfig {
            name: "qgc".into(),
            address: "udpout:127.0.0.1:14550".parse().unwrap(),
            allow_msg_ids: allow.to_vec(),
            deny_msg_ids: deny.to_vec(),
        }
    }

    #[test]
    fn an_empty_allow_list_forwards_everything_not_denied() {
        let r = route(&[], &[111]);
        assert!(r.forwards(0));
        assert!(r.forwards(30));
        assert!(!r.forwards(111));
    }

    #[test]
    fn an_allow_list_forwards_only_its_ids() {
        let r = route(&[0, 30], &[]);
        assert!(r.forwards(0));
        assert!(r.forwards(30));
        assert!(!r.forwards(33));
    }
}
