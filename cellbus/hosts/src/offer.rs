//! A run offered to a host daemon (feature `multi-host`): the harness asks, the daemon
//! answers whether it takes it. Both sides check each other's versions first, so a daemon
//! and a harness from different builds refuse each other with a message that names both.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use zenoh::{Session, Wait};

use crate::session::OFFER_KEY;

/// The version of what a harness and a daemon say to each other; bumped at every change of
/// `Offer` or `Answer`.
pub const HOST_PROTOCOL_VERSION: u32 = 3;

/// What a harness offers a daemon: a share of a run, and everything its robots need.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Offer {
    /// `HOST_PROTOCOL_VERSION` of the harness's build.
    pub host_protocol: u32,
    /// The tick protocol the harness's robots speak (`protocol::PROTOCOL_VERSION`).
    pub tick_protocol: u32,
    /// The run's id: every key of its traffic carries it.
    pub run: String,
    /// Which extra host the daemon is in the run (1..), as `Placement` numbers them.
    pub host: usize,
    /// The robots the daemon is to run: `first .. first + count`.
    pub first: u32,
    pub count: u32,
    /// The run's robots N and cells (every cell bus is sized for N).
    pub robots: u32,
    pub cells: u32,
    /// What every robot process knows before the run (the agent's spec, JSON), as the
    /// harness wrote it for its own robots; the daemon puts in its own namespace.
    pub spec: String,
}

impl Offer {
    /// An offer from this build of robots `first .. first + count` of run `run` (N =
    /// `robots` in `cells` cells) to extra host `host`, with the robots' spec `spec`.
    pub fn new(run: &str, host: usize, robots: std::ops::Range<u32>, total: u32, cells: u32, spec: String) -> Offer {
        Offer {
            host_protocol: HOST_PROTOCOL_VERSION,
            tick_protocol: protocol::PROTOCOL_VERSION,
            run: run.to_string(),
            host,
            first: robots.start,
            count: robots.len() as u32,
            robots: total,
            cells,
            spec,
        }
    }

    /// The robots offered.
    pub fn share(&self) -> std::ops::Range<u32> {
        self.first..self.first.saturating_add(self.count)
    }
}

/// A daemon's answer to an offer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "answer")]
pub enum Answer {
    Accepted,
    /// Refused, and why, in words for the user.
    Refused {
        reason: String,
    },
}

/// The versions of a daemon and of an offer that came to it: the reason to refuse it, if
/// they differ.
pub fn version_mismatch(offer: &Offer) -> Option<String> {
    let ours = (HOST_PROTOCOL_VERSION, protocol::PROTOCOL_VERSION);
    let theirs = (offer.host_protocol, offer.tick_protocol);
    (ours != theirs).then(|| {
        format!(
            "the harness speaks host protocol {} and tick protocol {}, this daemon {} and {}: install the same gyreswarm build on every machine",
            theirs.0, theirs.1, ours.0, ours.1
        )
    })
}

/// Why an offer came to nothing.
#[derive(Debug, thiserror::Error)]
pub enum OfferError {
    /// No daemon answered within the time given.
    #[error(
        "no host daemon answered within {waited_ms} ms: is `harness host` running there, is its endpoint the one given, and were the credentials it asks for given (the same --secret file; a certificate of its --tls-ca)? A daemon logs every connection it refuses"
    )]
    NoAnswer { waited_ms: u64 },
    /// The daemon refused it.
    #[error("the host daemon refused the run: {reason}")]
    Refused { reason: String },
    /// The answer was not one this build reads.
    #[error("the host daemon's answer is not one this build reads ({0}): install the same gyreswarm build on every machine")]
    Unreadable(String),
    /// Zenoh failed.
    #[error("cannot reach the host daemon: {0}")]
    Zenoh(zenoh::Error),
}

/// Take offers on `session` from now on (until the returned queryable is dropped): each is
/// answered with `decide(offer)`, after the version check (a mismatch is refused without
/// asking `decide`); an offer this build cannot read is refused saying so.
pub fn serve<F>(session: &Session, decide: F) -> Result<Serving, zenoh::Error>
where
    F: Fn(&Offer) -> Answer + Send + Sync + 'static,
{
    session
        .declare_queryable(OFFER_KEY)
        .callback(move |query| {
            let body = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
            let answer = match serde_json::from_slice::<Offer>(&body) {
                Ok(offer) => match version_mismatch(&offer) {
                    Some(reason) => Answer::Refused { reason },
                    None => decide(&offer),
                },
                Err(e) => Answer::Refused {
                    reason: format!("the offer is not one this daemon reads ({e}): install the same gyreswarm build on every machine"),
                },
            };
            let bytes = serde_json::to_vec(&answer).unwrap_or_default();
            if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
                // The harness gets no answer and says so.
                tracing::warn!(error = %e, "cannot answer an offer");
            }
        })
        .wait()
        .map(Serving)
}

/// A daemon taking offers, until dropped.
#[derive(Debug)]
pub struct Serving(#[allow(dead_code)] zenoh::query::Queryable<()>);

/// Offer `offer` to the daemon `session` is connected to and wait up to `patience` for its
/// answer. A daemon that is just starting is asked again every 100 ms until then.
pub fn make(session: &Session, offer: &Offer, patience: Duration) -> Result<(), OfferError> {
    let started = std::time::Instant::now();
    let body = serde_json::to_vec(offer).map_err(|e| OfferError::Unreadable(e.to_string()))?;
    loop {
        let left = patience.saturating_sub(started.elapsed());
        let replies =
            session.get(OFFER_KEY).payload(body.clone()).timeout(left.max(Duration::from_millis(1))).wait().map_err(OfferError::Zenoh)?;
        if let Ok(reply) = replies.recv() {
            let sample = reply.result().map_err(|e| OfferError::Unreadable(format!("{:?}", e.payload().try_to_string())))?;
            let bytes = sample.payload().to_bytes();
            return match serde_json::from_slice::<Answer>(&bytes) {
                Ok(Answer::Accepted) => Ok(()),
                Ok(Answer::Refused { reason }) => Err(OfferError::Refused { reason }),
                Err(e) => Err(OfferError::Unreadable(e.to_string())),
            };
        }
        if started.elapsed() >= patience {
            return Err(OfferError::NoAnswer { waited_ms: started.elapsed().as_millis() as u64 });
        }
        std::thread::sleep(Duration::from_millis(100).min(patience.saturating_sub(started.elapsed())));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session;
    use crate::session::testing::pair;

    #[test]
    fn a_daemon_answers_offers_of_its_own_build_and_refuses_other_versions_naming_both() {
        let (daemon, harness) = pair();
        let _serving = serve(&daemon, |offer| {
            if offer.count <= 100 {
                Answer::Accepted
            } else {
                Answer::Refused { reason: format!("{} robots is more than 100", offer.count) }
            }
        })
        .expect("serve");
        let patience = Duration::from_secs(10);
        let offer = |count: u32| Offer::new("run-a", 1, 10..10 + count, 500, 16, "{}".into());
        make(&harness, &offer(40), patience).expect("accepted");
        match make(&harness, &offer(400), patience) {
            Err(OfferError::Refused { reason }) => assert!(reason.contains("400 robots"), "{reason}"),
            other => panic!("expected a refusal, got {other:?}"),
        }
        let other_build = Offer { host_protocol: HOST_PROTOCOL_VERSION + 1, ..offer(40) };
        match make(&harness, &other_build, patience) {
            Err(OfferError::Refused { reason }) => {
                let both = format!(
                    "host protocol {} and tick protocol {}, this daemon {HOST_PROTOCOL_VERSION}",
                    HOST_PROTOCOL_VERSION + 1,
                    protocol::PROTOCOL_VERSION
                );
                assert!(reason.contains(&both), "{reason}");
            }
            other => panic!("expected a refusal, got {other:?}"),
        }
    }

    #[test]
    fn an_offer_nobody_takes_ends_after_its_patience_saying_where_to_look() {
        let lonely = session::open(&[], &[], &crate::Credentials::default()).expect("a session of its own");
        let e = make(&lonely, &Offer::new("run-b", 1, 0..1, 1, 1, String::new()), Duration::from_millis(300)).expect_err("nobody serves");
        assert!(matches!(e, OfferError::NoAnswer { .. }), "{e}");
        assert!(e.to_string().contains("harness host"), "{e}");
    }
}
