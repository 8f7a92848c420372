//! What this build of Zenoh can honour, and [`check_supported`], which refuses the rest.
//!
//! Zenoh accepts a config that names a link or an authentication its build lacks and
//! then ignores it: a `transport/auth/pubkey` block would be accepted and authenticate
//! nobody. fleetsim builds zenoh with the links in [`LINK_PROTOCOLS`] and with
//! user-password authentication (`auth_usrpwd`); every other feature is refused at
//! startup, by name.

use crate::ZenohArgsError;
use serde_json::Value;

/// The link protocols this build supports, as endpoint prefixes (`tls/host:port`).
pub const LINK_PROTOCOLS: &[&str] = &["tcp", "udp", "unixsock-stream", "tls"];

/// Config sections that need a zenoh feature this build does not have: any value set in
/// them (anything but `null`, `false`, `{}` or `[]`) is an error.
const UNBUILT: &[(&str, &str)] = &[
    (
        "transport/auth/pubkey",
        "public-key authentication (zenoh feature `auth_pubkey`)",
    ),
    (
        "transport/unicast/compression/enabled",
        "compression (zenoh feature `transport_compression`)",
    ),
    (
        "transport/multicast/compression/enabled",
        "compression (zenoh feature `transport_compression`)",
    ),
    (
        "plugins_loading/enabled",
        "plugins (zenoh feature `plugins`)",
    ),
    ("plugins", "plugins (zenoh feature `plugins`)"),
];

/// Refuse a config that asks for something this build cannot do: an endpoint or a
/// `transport/link/protocols` entry outside [`LINK_PROTOCOLS`], or a section of
/// [`UNBUILT`].
pub fn check_supported(c: &zenoh::Config) -> Result<(), ZenohArgsError> {
    for key in [
        "listen/endpoints",
        "connect/endpoints",
        "transport/link/protocols",
    ] {
        for s in endpoints(c, key) {
            let protocol = s.split_once('/').map_or(s.as_str(), |(p, _)| p);
            if !LINK_PROTOCOLS.contains(&protocol) {
                return Err(ZenohArgsError::Unsupported {
                    key: key.to_string(),
                    message: format!(
                        "`{s}`: this build supports the links {} only",
                        LINK_PROTOCOLS.join(", ")
                    ),
                });
            }
        }
    }
    for (key, what) in UNBUILT {
        if set(&json(c, key)) {
            return Err(ZenohArgsError::Unsupported {
                key: key.to_string(),
                message: format!("this build has no {what}"),
            });
        }
    }
    Ok(())
}

/// The endpoint strings of `key` (`listen/endpoints`, `connect/endpoints`).
pub(crate) fn endpoints(c: &zenoh::Config, key: &str) -> Vec<String> {
    let mut found = Vec::new();
    strings(&json(c, key), &mut found);
    found
}

/// The endpoint strings of `key` that the config's own mode uses: where a list is given
/// per mode (`{ router: [...], peer: [...], client: [...] }`, Zenoh's defaults), its
/// mode's list (Zenoh's default mode is peer).
pub(crate) fn mode_endpoints(c: &zenoh::Config, key: &str) -> Vec<String> {
    let v = match json(c, key) {
        Value::Object(mut per_mode) => {
            let mode = match json(c, "mode") {
                Value::String(m) => m,
                _ => "peer".to_string(),
            };
            per_mode.remove(&mode).unwrap_or(Value::Null)
        }
        v => v,
    };
    let mut found = Vec::new();
    strings(&v, &mut found);
    found
}

fn json(c: &zenoh::Config, key: &str) -> Value {
    c.get_json(key)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or(Value::Null)
}

/// Every string in `v` (endpoint lists are arrays, or objects of arrays per mode).
fn strings(v: &Value, out: &mut Vec<String>) {
    match v {
        Value::String(s) => out.push(s.clone()),
        Value::Array(a) => a.iter().for_each(|v| strings(v, out)),
        Value::Object(o) => o.values().for_each(|v| strings(v, out)),
        _ => {}
    }
}

/// Whether `v` asks for anything.
fn set(v: &Value) -> bool {
    match v {
        Value::Null | Value::Bool(false) => false,
        Value::Array(a) => a.iter().any(set),
        Value::Object(o) => o.values().any(set),
        _ => true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(json5: &str) -> zenoh::Config {
        zenoh::Config::from_json5(json5).expect("a valid json5 config")
    }

    #[test]
    fn the_default_config_is_supported() {
        check_supported(&zenoh::Config::default()).expect("supported");
        check_supported(&config(
            r#"{ listen: { endpoints: ["tls/127.0.0.1:7447", "tcp/127.0.0.1:7448"] },
                 transport: { auth: { usrpwd: { user: "a", password: "b" } } } }"#,
        ))
        .expect("tls and usrpwd are built");
    }

    #[test]
    fn unbuilt_links_and_features_are_errors() {
        for (json5, key, names) in [
            (
                r#"{ connect: { endpoints: ["quic/127.0.0.1:7447"] } }"#,
                "connect/endpoints",
                "quic/127.0.0.1:7447",
            ),
            (
                r#"{ listen: { endpoints: { router: ["ws/127.0.0.1:7447"] } } }"#,
                "listen/endpoints",
                "ws/127.0.0.1:7447",
            ),
            (
                r#"{ transport: { link: { protocols: ["tls", "quic"] } } }"#,
                "transport/link/protocols",
                "quic",
            ),
            (
                r#"{ transport: { auth: { pubkey: { key_size: 2048 } } } }"#,
                "transport/auth/pubkey",
                "auth_pubkey",
            ),
            (
                r#"{ transport: { unicast: { compression: { enabled: true } } } }"#,
                "transport/unicast/compression/enabled",
                "transport_compression",
            ),
        ] {
            let e = check_supported(&config(json5))
                .expect_err(json5)
                .to_string();
            assert!(e.contains(key) && e.contains(names), "{json5}: {e}");
        }
    }
}
