//! Network endpoints, written as Zenoh writes them: `tcp/HOST:PORT` or `tls/HOST:PORT`, the
//! host an IPv4 or IPv6 address (IPv6 in brackets) or a name.
//!
//! The safety rule for a daemon: without credentials it may listen on loopback addresses
//! only (`check_listen`); any other address needs a shared secret or mutual TLS.

use std::fmt;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr};
use std::str::FromStr;

/// How an endpoint carries its traffic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// Plain TCP: nothing is encrypted.
    Tcp,
    /// TLS over TCP.
    Tls,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Tcp => "tcp",
            Transport::Tls => "tls",
        }
    }
}

/// A parsed endpoint.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    pub transport: Transport,
    /// An address or a host name, without brackets.
    pub host: String,
    /// 0 when listening means any free port.
    pub port: u16,
}

/// Why an endpoint could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EndpointError {
    /// It does not start with a transport this project speaks.
    #[error("endpoint `{given}`: it must start with `tcp/` or `tls/`, as in `tcp/192.168.1.20:7447`")]
    Transport { given: String },
    /// The part after the transport is not `HOST:PORT`.
    #[error("endpoint `{given}`: expected `HOST:PORT` after the transport, as in `tcp/192.168.1.20:7447` or `tcp/[::1]:7447`")]
    Address { given: String },
    /// The port is not a number from 0 to 65535.
    #[error("endpoint `{given}`: the port `{port}` is not a number from 0 to 65535")]
    Port { given: String, port: String },
}

impl FromStr for Endpoint {
    type Err = EndpointError;

    fn from_str(given: &str) -> Result<Endpoint, EndpointError> {
        let (transport, rest) = match given.split_once('/') {
            Some(("tcp", rest)) => (Transport::Tcp, rest),
            Some(("tls", rest)) => (Transport::Tls, rest),
            _ => return Err(EndpointError::Transport { given: given.to_string() }),
        };
        let address = || EndpointError::Address { given: given.to_string() };
        let (host, port) = match rest.strip_prefix('[') {
            // [IPv6]:port
            Some(bracketed) => {
                let (host, after) = bracketed.split_once(']').ok_or_else(address)?;
                (host, after.strip_prefix(':').ok_or_else(address)?)
            }
            None => rest.rsplit_once(':').ok_or_else(address)?,
        };
        if host.is_empty() || host.contains(['/', '[', ']']) || (host.contains(':') && !rest.starts_with('[')) {
            return Err(address());
        }
        let port = port.parse().map_err(|_| EndpointError::Port { given: given.to_string(), port: port.to_string() })?;
        Ok(Endpoint { transport, host: host.to_string(), port })
    }
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.host.contains(':') {
            write!(f, "{}/[{}]:{}", self.transport.name(), self.host, self.port)
        } else {
            write!(f, "{}/{}:{}", self.transport.name(), self.host, self.port)
        }
    }
}

impl Endpoint {
    /// Whether the endpoint is reachable only from this machine: an address of 127.0.0.0/8,
    /// `::1`, or the name `localhost`. Any other name counts as not loopback, since it may
    /// resolve to anything.
    pub fn is_loopback(&self) -> bool {
        if self.host.eq_ignore_ascii_case("localhost") {
            return true;
        }
        match self.host.parse::<IpAddr>() {
            Ok(IpAddr::V4(a)) => a.is_loopback(),
            Ok(IpAddr::V6(a)) => a.is_loopback() || a.to_ipv4_mapped().is_some_and(|a: Ipv4Addr| a.is_loopback()),
            Err(_) => false,
        }
    }

    /// Whether the endpoint listens on every interface (`0.0.0.0` or `[::]`).
    pub fn is_any(&self) -> bool {
        matches!(self.host.parse::<IpAddr>(), Ok(IpAddr::V4(a)) if a == Ipv4Addr::UNSPECIFIED)
            || matches!(self.host.parse::<IpAddr>(), Ok(IpAddr::V6(a)) if a == Ipv6Addr::UNSPECIFIED)
    }
}

/// Why a daemon may not listen where it was asked.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ListenError {
    /// A non-loopback endpoint without a shared secret or mutual TLS.
    #[error(
        "refusing to listen on `{endpoint}` without credentials: anyone who reaches it could start processes here. Listen on a loopback address (`tcp/127.0.0.1:7447`), or give a shared secret (`--secret FILE`, the same file to the harness) or mutual TLS (a `tls/` endpoint with `--tls-cert`, `--tls-key` and `--tls-ca`)"
    )]
    NotLoopback { endpoint: String },
    /// Mutual TLS was asked for on a plain TCP endpoint.
    #[error("`{endpoint}` is plain TCP, but certificates were given: write it as `tls/...` to use them")]
    TlsOnTcp { endpoint: String },
    /// A TLS endpoint without certificates.
    #[error("`{endpoint}` is a TLS endpoint: give mutual TLS's files too (--tls-cert, --tls-key, --tls-ca)")]
    TlsWithoutFiles { endpoint: String },
}

/// The daemon's rule for where it listens: with no credentials (`secret` false, no `tls`),
/// loopback endpoints only; with a shared secret, anywhere; with mutual TLS, only on `tls/`
/// endpoints (and `tls/` endpoints only with it).
pub fn check_listen(endpoints: &[Endpoint], secret: bool, tls: bool) -> Result<(), ListenError> {
    for e in endpoints {
        if tls && e.transport == Transport::Tcp {
            return Err(ListenError::TlsOnTcp { endpoint: e.to_string() });
        }
        if !tls && e.transport == Transport::Tls {
            return Err(ListenError::TlsWithoutFiles { endpoint: e.to_string() });
        }
        if !secret && !tls && !e.is_loopback() {
            return Err(ListenError::NotLoopback { endpoint: e.to_string() });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(s: &str) -> Endpoint {
        s.parse().unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn endpoints_are_read_and_written_back_as_zenoh_writes_them() {
        for s in ["tcp/127.0.0.1:7447", "tls/192.168.1.20:0", "tcp/[::1]:7447", "tcp/[::]:80", "tcp/host-b.lan:7447"] {
            assert_eq!(ep(s).to_string(), s);
        }
        assert_eq!(ep("tcp/[fe80::1]:9").host, "fe80::1");
        assert_eq!(ep("tls/10.0.0.2:7448").transport, Transport::Tls);
    }

    #[test]
    fn a_bad_endpoint_is_refused_naming_what_is_wrong() {
        let err = |s: &str| s.parse::<Endpoint>().expect_err(s);
        assert!(matches!(err("udp/1.2.3.4:5"), EndpointError::Transport { .. }));
        assert!(matches!(err("127.0.0.1:7447"), EndpointError::Transport { .. }));
        assert!(matches!(err("tcp/127.0.0.1"), EndpointError::Address { .. }));
        assert!(matches!(err("tcp/::1:7447"), EndpointError::Address { .. }));
        assert!(matches!(err("tcp/[::1]7447"), EndpointError::Address { .. }));
        assert!(matches!(err("tcp/:7447"), EndpointError::Address { .. }));
        assert!(matches!(err("tcp/1.2.3.4:70000"), EndpointError::Port { .. }));
        assert!(err("tcp/1.2.3.4:x").to_string().contains("`x`"));
    }

    #[test]
    fn only_loopback_addresses_count_as_loopback() {
        for s in ["tcp/127.0.0.1:1", "tcp/127.8.9.10:1", "tcp/[::1]:1", "tcp/localhost:1", "tcp/[::ffff:127.0.0.1]:1"] {
            assert!(ep(s).is_loopback(), "{s}");
        }
        for s in ["tcp/0.0.0.0:1", "tcp/[::]:1", "tcp/10.0.0.1:1", "tcp/host-b:1", "tcp/localhost.evil.example:1"] {
            assert!(!ep(s).is_loopback(), "{s}");
        }
        assert!(ep("tcp/0.0.0.0:1").is_any() && ep("tcp/[::]:1").is_any() && !ep("tcp/10.0.0.1:1").is_any());
    }

    #[test]
    fn a_daemon_without_credentials_listens_on_loopback_only() {
        let local = [ep("tcp/127.0.0.1:7447"), ep("tcp/[::1]:7447")];
        let open = [ep("tcp/0.0.0.0:7447")];
        assert_eq!(check_listen(&local, false, false), Ok(()));
        let refused = check_listen(&open, false, false).expect_err("no credentials");
        assert!(matches!(&refused, ListenError::NotLoopback { endpoint } if endpoint == "tcp/0.0.0.0:7447"));
        assert!(refused.to_string().contains("--secret FILE"), "{refused}");
        // A shared secret allows any address; mutual TLS needs tls/ endpoints.
        assert_eq!(check_listen(&open, true, false), Ok(()));
        assert!(matches!(check_listen(&open, false, true), Err(ListenError::TlsOnTcp { .. })));
        assert_eq!(check_listen(&[ep("tls/0.0.0.0:7447")], false, true), Ok(()));
        assert!(matches!(check_listen(&[ep("tls/127.0.0.1:7447")], true, false), Err(ListenError::TlsWithoutFiles { .. })));
    }
}
