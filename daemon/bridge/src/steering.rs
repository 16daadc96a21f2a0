//! Who may steer through this bridge, and who sent a command.
//!
//! Three ways, chosen at start: read-only (the default), every peer
//! (`--steer unauthenticated`, where the network is itself the boundary),
//! or authenticated operators (`--steer authenticated --operators FILE`).
//! Authenticated steering rests on Zenoh: its user/password authentication
//! lets only the users of the bridge's dictionary connect at all, and its
//! access control lets user `U` query only `piezod/*/*/command/U`, so the
//! key's last segment *is* the authenticated user. The bridge then
//! forwards the commands of the users its operators file names and refuses
//! the others' (viewers) with a reason; `deploy/zenoh/make-credentials.sh`
//! writes the dictionary, the access rules, the operators file and a client
//! configuration per user together.

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::Arc;

use protocol::{Reject, Rejection};

/// Whether and for whom the bridge forwards commands.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Steering {
    /// Every command is refused (code `denied`).
    ReadOnly,
    /// Commands from any peer that reaches the endpoint are forwarded.
    Unauthenticated,
    /// Commands of these Zenoh users are forwarded; other users may watch.
    Authenticated { operators: Arc<BTreeSet<String>> },
}

/// Who sent a command the bridge forwards, for its log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Sender {
    /// Nobody checked: the name, if any, is what the peer claims.
    Unauthenticated { claims: Option<String> },
    /// A Zenoh user the access rules tie to the key.
    Operator(String),
}

impl std::fmt::Display for Sender {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Sender::Unauthenticated { claims: None } => f.write_str("an unauthenticated peer"),
            Sender::Unauthenticated { claims: Some(c) } => write!(f, "an unauthenticated peer claiming '{c}'"),
            Sender::Operator(u) => write!(f, "operator '{u}' (authenticated by Zenoh)"),
        }
    }
}

impl Steering {
    /// Authenticated steering for the users `operators` names (one per
    /// line, `#` comments), if `zenoh` authenticates and controls access.
    pub fn authenticated(operators: &Path, zenoh: &zenoh::Config) -> Result<Self, String> {
        let text = std::fs::read_to_string(operators).map_err(|e| format!("{}: {e}", operators.display()))?;
        let names: BTreeSet<String> = text
            .lines()
            .map(|l| l.split('#').next().unwrap_or_default().trim())
            .filter(|l| !l.is_empty())
            .map(str::to_owned)
            .collect();
        if let Some(bad) = names.iter().find(|n| !protocol::remote::is_key_segment(n)) {
            return Err(format!("{}: '{bad}' cannot be a Zenoh user in a key", operators.display()));
        }
        let get = |key: &str| zenoh.get_json(key).unwrap_or_default();
        let needs = |what: &str| {
            format!(
                "--steer authenticated needs a Zenoh configuration with {what} (deploy/zenoh/make-credentials.sh writes one)"
            )
        };
        if matches!(get("transport/auth/usrpwd/dictionary_file").as_str(), "" | "null") {
            return Err(needs("transport.auth.usrpwd.dictionary_file: only its users may connect"));
        }
        if get("access_control/enabled") != "true" || get("access_control/default_permission") != "\"deny\"" {
            return Err(needs("access_control enabled and default_permission \"deny\""));
        }
        Ok(Steering::Authenticated { operators: Arc::new(names) })
    }

    /// Who sent a command on the key whose segment after `command` is
    /// `user`, if this bridge forwards it; the refusal otherwise.
    pub fn judge(&self, user: Option<&str>) -> Result<Sender, Rejection> {
        match (self, user) {
            (Steering::ReadOnly, _) => Err(Rejection::new(
                Reject::Denied,
                "this bridge is read-only: it forwards no commands until started with --steer (deploy/SECURITY.md)",
            )),
            (Steering::Unauthenticated, claims) => Ok(Sender::Unauthenticated { claims: claims.map(str::to_owned) }),
            (Steering::Authenticated { .. }, None) => Err(Rejection::new(
                Reject::Denied,
                "this bridge steers for authenticated operators: send to …/command/<your Zenoh user> \
                 (piezoctl and the Python package do, given the user's Zenoh configuration)",
            )),
            (Steering::Authenticated { operators }, Some(u)) if operators.contains(u) => {
                Ok(Sender::Operator(u.to_owned()))
            }
            (Steering::Authenticated { .. }, Some(u)) => Err(Rejection::new(
                Reject::Denied,
                format!("'{u}' may watch, not steer: not an operator of this bridge"),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn operators(names: &[&str]) -> Steering {
        Steering::Authenticated { operators: Arc::new(names.iter().map(|n| (*n).to_owned()).collect()) }
    }

    #[test]
    fn only_named_operators_steer_and_the_others_are_told_why() {
        let s = operators(&["alice"]);
        assert_eq!(s.judge(Some("alice")), Ok(Sender::Operator("alice".into())));
        let bob = s.judge(Some("bob")).unwrap_err();
        assert_eq!(bob.code, Reject::Denied);
        assert!(bob.reason.contains("'bob' may watch"), "{}", bob.reason);
        assert_eq!(s.judge(None).unwrap_err().code, Reject::Denied);
        assert_eq!(Steering::ReadOnly.judge(Some("alice")).unwrap_err().code, Reject::Denied);
        assert_eq!(Steering::Unauthenticated.judge(None), Ok(Sender::Unauthenticated { claims: None }));
    }

    #[test]
    fn authenticated_steering_needs_authentication_and_access_control() {
        let dir = std::env::temp_dir().join(format!("piezod-bridge-steer-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ops = dir.join("operators");
        std::fs::write(&ops, "# who steers\nalice\n\n").unwrap();
        let mut c = zenoh::Config::default();
        let open = Steering::authenticated(&ops, &c).unwrap_err();
        assert!(open.contains("dictionary_file"), "{open}");
        c.insert_json5("transport/auth/usrpwd/dictionary_file", "\"/x\"").unwrap();
        let no_acl = Steering::authenticated(&ops, &c).unwrap_err();
        assert!(no_acl.contains("access_control"), "{no_acl}");
        c.insert_json5("access_control", r#"{ "enabled": true, "default_permission": "deny" }"#).unwrap();
        assert_eq!(Steering::authenticated(&ops, &c).unwrap(), operators(&["alice"]));
    }
}
