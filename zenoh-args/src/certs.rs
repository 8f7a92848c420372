//! TLS material for a secured deployment: a certificate authority, the router's
//! certificate and one client certificate per role, written as PEM files.
//!
//! The role is the certificate's common name (CN); a Zenoh ACL names it in a subject's
//! `cert_common_names` (mutual TLS). Keys are generated here, on the user's machine, and
//! never shipped: `fleetsim certs DIR` writes a fresh set, the tests one per run.

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use std::path::{Path, PathBuf};

/// The roles of `examples/secure/`: one client certificate each.
pub const ROLES: &[&str] = &["server", "operator", "driver", "team-a", "viewer"];

/// The router certificate's common name. Its subject alternative names are
/// `localhost` and `127.0.0.1`, the names clients connect to.
pub const ROUTER: &str = "fleetsim-router";

#[derive(Debug, thiserror::Error)]
pub enum CertsError {
    #[error("role {name:?}: {why}")]
    Role { name: String, why: &'static str },
    #[error("cannot make a certificate for {name:?}: {source}")]
    Make {
        name: String,
        #[source]
        source: rcgen::Error,
    },
    #[error("cannot write {path:?}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// The files [`generate`] wrote.
#[derive(Debug, Clone)]
pub struct Written {
    pub dir: PathBuf,
    /// `ca.pem`: the authority every side trusts.
    pub ca: PathBuf,
}

impl Written {
    /// `<name>.pem`, the certificate of `name` (a role, or [`ROUTER`]).
    pub fn cert(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.pem"))
    }

    /// `<name>.key`, its private key.
    pub fn key(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.key"))
    }
}

/// Write a new authority (`ca.pem`; its key is not kept), the router's certificate
/// and a client certificate for each of `names` into `dir` (created if missing).
/// Private keys are written readable by their owner only.
pub fn generate(dir: &Path, names: &[&str]) -> Result<Written, CertsError> {
    check_roles(names)?;
    let make = |name: &str| {
        let name = name.to_string();
        move |source| CertsError::Make { name, source }
    };
    std::fs::create_dir_all(dir).map_err(|source| CertsError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut ca = CertificateParams::new(Vec::<String>::new()).map_err(make("ca"))?;
    ca.distinguished_name
        .push(DnType::CommonName, "fleetsim certificate authority");
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let ca_key = KeyPair::generate().map_err(make("ca"))?;
    let ca_cert = ca.self_signed(&ca_key).map_err(make("ca"))?;
    let written = Written {
        dir: dir.to_path_buf(),
        ca: dir.join("ca.pem"),
    };
    write(&written.ca, &ca_cert.pem(), false)?;
    let issuer = Issuer::new(ca, ca_key);
    let leaf = |name: &str, sans: Vec<String>| -> Result<(), CertsError> {
        let mut p = CertificateParams::new(sans).map_err(make(name))?;
        p.distinguished_name.push(DnType::CommonName, name);
        p.use_authority_key_identifier_extension = true;
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        let key = KeyPair::generate().map_err(make(name))?;
        let cert = p.signed_by(&key, &issuer).map_err(make(name))?;
        write(&written.cert(name), &cert.pem(), false)?;
        write(&written.key(name), &key.serialize_pem(), true)
    };
    leaf(ROUTER, vec!["localhost".into(), "127.0.0.1".into()])?;
    for name in names {
        leaf(name, Vec::new())?;
    }
    Ok(written)
}

/// Role names are file names in the directory and common names in the ACL: 1 to 64
/// characters of `[A-Za-z0-9_.-]`, not starting with a dot, each once, none the
/// router's.
fn check_roles(names: &[&str]) -> Result<(), CertsError> {
    let bad = |name: &str, why| CertsError::Role {
        name: name.chars().take(64).collect(),
        why,
    };
    let mut seen = std::collections::HashSet::new();
    for &name in names {
        if name.is_empty()
            || name.len() > 64
            || name.starts_with('.')
            || !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-'))
        {
            return Err(bad(
                name,
                "a role is 1 to 64 characters of [A-Za-z0-9_.-], not starting with a dot",
            ));
        }
        if name == ROUTER || name == "ca" {
            return Err(bad(
                name,
                "the router's and the authority's names are taken",
            ));
        }
        if !seen.insert(name) {
            return Err(bad(name, "given twice"));
        }
    }
    Ok(())
}

fn write(path: &Path, text: &str, private: bool) -> Result<(), CertsError> {
    let err = |source| CertsError::Write {
        path: path.to_path_buf(),
        source,
    };
    std::fs::write(path, text).map_err(err)?;
    #[cfg(unix)]
    if private {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).map_err(err)?;
    }
    #[cfg(not(unix))]
    let _ = private;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn role_names_that_are_not_plain_file_names_are_refused_before_anything_is_written() {
        let dir = std::env::temp_dir().join(format!("fleetsim-certs-{}", std::process::id()));
        for roles in [
            &["../outside"][..],
            &[""],
            &[".hidden"],
            &[ROUTER],
            &["ca"],
            &["viewer", "viewer"],
            &["a b"],
        ] {
            let e = generate(&dir, roles).expect_err("a bad role");
            assert!(matches!(e, CertsError::Role { .. }), "{roles:?}: {e}");
            assert!(!dir.exists(), "{roles:?}: nothing written");
        }
    }
}
