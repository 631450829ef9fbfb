//! What a daemon asks of a harness before it takes a run from it, and what a harness and its
//! world process present: a shared secret (a file given to both) or mutual TLS (a
//! certificate, its key and the certificate authority that signed every machine's, given by
//! path). Both may be used together.
//!
//! The secret never crosses the network: Zenoh's user/password check sends a keyed hash of a
//! challenge (`auth_usrpwd`). It proves the harness to the daemon; it does not encrypt the
//! run's traffic. Mutual TLS proves each side to the other and encrypts everything.
//!
//! Files are read and checked here, before any session opens, so that a wrong file is named
//! with its fix rather than surfacing as a failed handshake.

use std::fmt;
use std::path::{Path, PathBuf};

use crate::endpoint::{Endpoint, Transport};

/// The fewest characters a shared secret may have.
pub const SECRET_MIN: usize = 16;

/// How to make a secret, for error messages and the README.
pub const MAKE_SECRET: &str = "head -c 32 /dev/urandom | base64 > FILE && chmod 600 FILE";

/// The credential files a command was given (`--secret`, `--tls-cert`, `--tls-key`,
/// `--tls-ca`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CredentialFiles {
    pub secret: Option<PathBuf>,
    pub tls_cert: Option<PathBuf>,
    pub tls_key: Option<PathBuf>,
    pub tls_ca: Option<PathBuf>,
}

impl CredentialFiles {
    /// The same files as command-line arguments (`--secret FILE` ...), for a process that is
    /// handed them.
    pub fn args(&self) -> Vec<std::ffi::OsString> {
        let mut args = Vec::new();
        for (flag, path) in
            [("--secret", &self.secret), ("--tls-cert", &self.tls_cert), ("--tls-key", &self.tls_key), ("--tls-ca", &self.tls_ca)]
        {
            if let Some(p) = path {
                args.push(flag.into());
                args.push(p.clone().into_os_string());
            }
        }
        args
    }
}

/// A shared secret, read from its file. Its `Debug` does not show it.
#[derive(Clone, PartialEq, Eq)]
pub struct Secret {
    pub path: PathBuf,
    value: String,
}

impl fmt::Debug for Secret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Secret({}, {} characters)", self.path.display(), self.value.len())
    }
}

impl Secret {
    /// The secret itself.
    pub fn value(&self) -> &str {
        &self.value
    }
}

/// The files of mutual TLS, each checked to be PEM.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tls {
    /// This machine's certificate, signed by `ca`.
    pub cert: PathBuf,
    /// Its private key.
    pub key: PathBuf,
    /// The certificate authority every machine of the run trusts.
    pub ca: PathBuf,
}

/// What a session presents and asks for.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Credentials {
    pub secret: Option<Secret>,
    pub tls: Option<Tls>,
}

/// Why credentials could not be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CredentialError {
    #[error("cannot read the {what} `{}`: {error}", path.display())]
    Unreadable { what: &'static str, path: PathBuf, error: String },
    #[error(
        "the shared secret `{}` has {len} characters; it needs at least {SECRET_MIN}. Make one with `{MAKE_SECRET}` and give the same file to the daemon and the harness",
        path.display()
    )]
    ShortSecret { path: PathBuf, len: usize },
    #[error(
        "the shared secret `{}` has more than one line; it must be one line (make one with `{MAKE_SECRET}`)",
        path.display()
    )]
    SecretLines { path: PathBuf },
    #[error("mutual TLS needs all three of --tls-cert, --tls-key and --tls-ca; {missing} is missing")]
    TlsIncomplete { missing: &'static str },
    #[error("the {what} `{}` is not PEM (no `-----BEGIN {label}` line): give the PEM file, as `openssl` writes it", path.display())]
    NotPem { what: &'static str, path: PathBuf, label: &'static str },
}

fn read(what: &'static str, path: &Path) -> Result<String, CredentialError> {
    std::fs::read_to_string(path).map_err(|e| CredentialError::Unreadable { what, path: path.to_path_buf(), error: e.to_string() })
}

fn pem(what: &'static str, path: &Path, label: &'static str) -> Result<PathBuf, CredentialError> {
    let text = read(what, path)?;
    let found = text.lines().any(|l| l.starts_with("-----BEGIN ") && l.contains(label));
    if !found {
        return Err(CredentialError::NotPem { what, path: path.to_path_buf(), label });
    }
    Ok(path.to_path_buf())
}

impl Credentials {
    /// Read and check the files given.
    pub fn load(files: &CredentialFiles) -> Result<Credentials, CredentialError> {
        let secret = match &files.secret {
            None => None,
            Some(path) => {
                let text = read("shared secret", path)?;
                let value = text.trim();
                if value.lines().count() > 1 {
                    return Err(CredentialError::SecretLines { path: path.clone() });
                }
                if value.chars().count() < SECRET_MIN {
                    return Err(CredentialError::ShortSecret { path: path.clone(), len: value.chars().count() });
                }
                warn_if_readable_by_others(path);
                Some(Secret { path: path.clone(), value: value.to_string() })
            }
        };
        let tls = match (&files.tls_cert, &files.tls_key, &files.tls_ca) {
            (None, None, None) => None,
            (Some(cert), Some(key), Some(ca)) => Some(Tls {
                cert: pem("certificate (--tls-cert)", cert, "CERTIFICATE")?,
                key: pem("private key (--tls-key)", key, "PRIVATE KEY")?,
                ca: pem("certificate authority (--tls-ca)", ca, "CERTIFICATE")?,
            }),
            (cert, key, _) => {
                let missing = if cert.is_none() {
                    "--tls-cert"
                } else if key.is_none() {
                    "--tls-key"
                } else {
                    "--tls-ca"
                };
                return Err(CredentialError::TlsIncomplete { missing });
            }
        };
        Ok(Credentials { secret, tls })
    }

    /// Whether any credential is given.
    pub fn any(&self) -> bool {
        self.secret.is_some() || self.tls.is_some()
    }

    /// In words, for the daemon's first line: what it asks of a harness.
    pub fn describe(&self) -> &'static str {
        match (&self.secret, &self.tls) {
            (None, None) => "loopback only: no credentials were given",
            (Some(_), None) => "a harness must present the shared secret; traffic is not encrypted",
            (None, Some(_)) => "mutual TLS: a harness must present a certificate of the CA given",
            (Some(_), Some(_)) => "mutual TLS and the shared secret",
        }
    }
}

#[cfg(unix)]
fn warn_if_readable_by_others(path: &Path) {
    use std::os::unix::fs::PermissionsExt;
    if let Ok(meta) = std::fs::metadata(path)
        && meta.permissions().mode() & 0o077 != 0
    {
        tracing::warn!(file = %path.display(), "the shared secret can be read by other users: `chmod 600` it");
    }
}

#[cfg(not(unix))]
fn warn_if_readable_by_others(_: &Path) {}

/// Why the endpoints a harness connects to do not fit its credentials.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConnectError {
    #[error("`{endpoint}` is a TLS endpoint: give mutual TLS's files too (--tls-cert, --tls-key, --tls-ca)")]
    TlsWithoutFiles { endpoint: String },
    #[error("`{endpoint}` is plain TCP, but certificates were given: write it as `tls/...` to use them")]
    TlsOnTcp { endpoint: String },
}

/// The rule for a side that connects: a `tls/` endpoint needs mutual TLS's files, and given
/// those, every endpoint must be `tls/` (certificates are not silently unused).
pub fn check_connect(endpoints: &[Endpoint], credentials: &Credentials) -> Result<(), ConnectError> {
    for e in endpoints {
        match (e.transport, credentials.tls.is_some()) {
            (Transport::Tls, false) => return Err(ConnectError::TlsWithoutFiles { endpoint: e.to_string() }),
            (Transport::Tcp, true) => return Err(ConnectError::TlsOnTcp { endpoint: e.to_string() }),
            _ => {}
        }
    }
    Ok(())
}

/// Credentials made for tests: a secret and a small certificate authority, by the `openssl`
/// command (which the test set-up installs).
#[doc(hidden)]
pub mod testing {
    use std::path::Path;
    use std::process::Command;

    use super::{CredentialFiles, Tls};

    fn openssl(dir: &Path, args: &[&str]) {
        let out = Command::new("openssl")
            .args(args)
            .current_dir(dir)
            .output()
            .unwrap_or_else(|e| panic!("cannot run `openssl` (the test set-up installs it: `apt-get install openssl`): {e}"));
        assert!(out.status.success(), "openssl {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    }

    /// Write a shared secret of 32 random bytes, base64, to `path` (mode 600).
    pub fn secret(path: &Path) -> CredentialFiles {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let mut bytes = [0u8; 32];
        std::fs::File::open("/dev/urandom").and_then(|mut f| std::io::Read::read_exact(&mut f, &mut bytes)).expect("random bytes");
        let text: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
        let mut file =
            std::fs::OpenOptions::new().write(true).create(true).truncate(true).mode(0o600).open(path).expect("the secret's file");
        writeln!(file, "{text}").expect("write the secret");
        CredentialFiles { secret: Some(path.to_path_buf()), ..Default::default() }
    }

    /// In `dir`, a certificate authority (`ca.pem`) and for each name in `machines` a
    /// certificate and key signed by it (`NAME.pem`, `NAME.key`) for the addresses `ips`,
    /// good as server and as client. Returns each machine's files.
    pub fn pki(dir: &Path, machines: &[&str], ips: &[&str]) -> Vec<Tls> {
        std::fs::create_dir_all(dir).expect("the certificates' directory");
        let ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes"];
        let mut ca = vec!["req", "-x509"];
        ca.extend(ec);
        ca.extend([
            "-keyout",
            "ca.key",
            "-out",
            "ca.pem",
            "-days",
            "2",
            "-subj",
            "/CN=gyreswarm test CA",
            "-addext",
            "basicConstraints=critical,CA:TRUE",
            "-addext",
            "keyUsage=critical,keyCertSign,cRLSign",
        ]);
        openssl(dir, &ca);
        let san: Vec<String> = ips.iter().map(|ip| format!("IP:{ip}")).collect();
        let ext = format!(
            "subjectAltName={}\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n",
            san.join(",")
        );
        std::fs::write(dir.join("ext.cnf"), ext).expect("extensions");
        machines
            .iter()
            .map(|m| {
                let (key, csr, pem, subj) = (format!("{m}.key"), format!("{m}.csr"), format!("{m}.pem"), format!("/CN={m}"));
                let mut req = vec!["req"];
                req.extend(ec);
                req.extend(["-keyout", &key, "-out", &csr, "-subj", &subj]);
                openssl(dir, &req);
                openssl(
                    dir,
                    &[
                        "x509",
                        "-req",
                        "-in",
                        &csr,
                        "-CA",
                        "ca.pem",
                        "-CAkey",
                        "ca.key",
                        "-CAcreateserial",
                        "-out",
                        &pem,
                        "-days",
                        "2",
                        "-extfile",
                        "ext.cnf",
                    ],
                );
                Tls { cert: dir.join(&pem), key: dir.join(&key), ca: dir.join("ca.pem") }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scratch directory, removed on drop.
    fn dir() -> tempfile::TempDir {
        tempfile::Builder::new().prefix("gs-cred-").tempdir().expect("scratch dir")
    }

    fn write(d: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
        let p = d.path().join(name);
        std::fs::write(&p, text).expect("write");
        p
    }

    #[test]
    fn a_secret_is_read_trimmed_and_refused_when_short_multiline_or_missing() {
        let d = dir();
        let good = write(&d, "good", "  c2VjcmV0LXNlY3JldC1zZWNyZXQ=\n");
        let got = Credentials::load(&CredentialFiles { secret: Some(good.clone()), ..Default::default() }).expect("good secret");
        assert_eq!(got.secret.as_ref().map(Secret::value), Some("c2VjcmV0LXNlY3JldC1zZWNyZXQ="));
        assert!(!format!("{got:?}").contains("c2VjcmV0"), "Debug hides the secret");
        let short = write(&d, "short", "abc\n");
        let e = Credentials::load(&CredentialFiles { secret: Some(short), ..Default::default() }).expect_err("short");
        assert!(matches!(e, CredentialError::ShortSecret { len: 3, .. }));
        assert!(e.to_string().contains("head -c 32 /dev/urandom"), "{e}");
        let lines = write(&d, "lines", "0123456789abcdef\n0123456789abcdef\n");
        assert!(matches!(
            Credentials::load(&CredentialFiles { secret: Some(lines), ..Default::default() }),
            Err(CredentialError::SecretLines { .. })
        ));
        let missing = d.path().join("nope");
        let e = Credentials::load(&CredentialFiles { secret: Some(missing.clone()), ..Default::default() }).expect_err("missing");
        assert!(e.to_string().contains(&missing.display().to_string()), "{e}");
    }

    #[test]
    fn mutual_tls_needs_three_pem_files() {
        let d = dir();
        let cert = write(&d, "cert.pem", "-----BEGIN CERTIFICATE-----\nMII\n-----END CERTIFICATE-----\n");
        let key = write(&d, "key.pem", "-----BEGIN PRIVATE KEY-----\nMII\n-----END PRIVATE KEY-----\n");
        let not_pem = write(&d, "ca.der", "\u{30}\u{82}");
        let files = CredentialFiles { tls_cert: Some(cert.clone()), tls_key: Some(key.clone()), tls_ca: Some(cert.clone()), secret: None };
        let got = Credentials::load(&files).expect("three PEM files");
        assert!(got.tls.is_some() && got.any());
        let e = Credentials::load(&CredentialFiles { tls_ca: None, ..files.clone() }).expect_err("no CA");
        assert_eq!(e, CredentialError::TlsIncomplete { missing: "--tls-ca" });
        let e = Credentials::load(&CredentialFiles { tls_ca: Some(not_pem), ..files.clone() }).expect_err("not PEM");
        assert!(matches!(e, CredentialError::NotPem { what: "certificate authority (--tls-ca)", .. }), "{e}");
        // A certificate given as the key is refused too.
        assert!(matches!(
            Credentials::load(&CredentialFiles { tls_key: Some(cert), ..files.clone() }),
            Err(CredentialError::NotPem { .. })
        ));
        assert_eq!(
            files.args().iter().map(|a| a.to_string_lossy().into_owned()).filter(|a| a.starts_with("--")).collect::<Vec<_>>(),
            ["--tls-cert", "--tls-key", "--tls-ca"]
        );
    }

    #[test]
    fn a_connecting_side_needs_certificates_for_tls_endpoints_and_tls_endpoints_for_certificates() {
        let tcp: Endpoint = "tcp/10.0.0.2:7447".parse().expect("endpoint");
        let tls: Endpoint = "tls/10.0.0.2:7447".parse().expect("endpoint");
        let none = Credentials::default();
        let with_tls =
            Credentials { secret: None, tls: Some(Tls { cert: PathBuf::from("c"), key: PathBuf::from("k"), ca: PathBuf::from("a") }) };
        assert_eq!(check_connect(std::slice::from_ref(&tcp), &none), Ok(()));
        assert!(matches!(check_connect(std::slice::from_ref(&tls), &none), Err(ConnectError::TlsWithoutFiles { .. })));
        assert!(matches!(check_connect(std::slice::from_ref(&tcp), &with_tls), Err(ConnectError::TlsOnTcp { .. })));
        assert_eq!(check_connect(&[tls], &with_tls), Ok(()));
    }
}
