//! The harness's side of a run across machines (feature `multi-host`): a control session to
//! each extra host's daemon, the harness's announcement on it (the daemon ends its share
//! once it goes), and the offer of that host's share with the robots' spec. The run's own
//! traffic goes between the world process and the daemons; these sessions carry only control.

use std::time::{Duration, Instant};

use anyhow::Context;
use hosts::Placement;
use hosts::offer::Offer;
use hosts::session::{Announced, Reports, Session};

use super::files::HostReport;
use super::procs::Swarm;

/// How long a daemon has to answer an offer.
const PATIENCE: Duration = Duration::from_secs(10);

/// How long the harness waits, once its own processes have ended, for the daemons' reports
/// of their shares (a daemon gives its robots up to 5 s to leave, then 2 s more).
const REPORTS: Duration = Duration::from_secs(10);

/// The control sessions of a run, held while it runs.
pub(super) struct Remote {
    held: Vec<(usize, Session, Announced, Reports)>,
}

/// How long a daemon has to carry out a fault order (the world waits 30 s in all).
const ORDER_PATIENCE: Duration = Duration::from_secs(20);

impl Remote {
    /// How the harness's faults reach the robots of run `run`'s extra hosts: an order to the
    /// host's daemon over its control session (`hosts::orders`).
    pub(super) fn faults(&self, run: &str) -> super::inject::RemoteFaults {
        let sessions: Vec<(usize, Session)> = self.held.iter().map(|(h, s, ..)| (*h, s.clone())).collect();
        let run = run.to_string();
        Box::new(move |host, fault| {
            let Some((_, session)) = sessions.iter().find(|(h, _)| *h == host) else {
                anyhow::bail!("this run has no host {host}");
            };
            let order = hosts::orders::FaultOrder {
                index: fault.index,
                kind: fault.kind.to_string(),
                tick: fault.tick,
                seconds: fault.seconds,
                robots: fault.robots.to_vec(),
            };
            Ok(hosts::orders::order(session, &run, host, &order, ORDER_PATIENCE)?)
        })
    }

    /// Put what each extra host reports of its share into `swarm`'s records; a host that
    /// does not report in time, or one of `killed` (by a `host-kill`), stays `reported: false`.
    pub(super) fn gather(&self, swarm: &mut Swarm, killed: &[usize]) {
        let until = Instant::now() + REPORTS;
        for (host, _, _, reports) in self.held.iter().filter(|(h, ..)| !killed.contains(h)) {
            let Some(bytes) = reports.recv(until.saturating_duration_since(Instant::now())) else {
                tracing::warn!(host, "the host's daemon did not report its processes in time");
                continue;
            };
            match serde_json::from_slice::<HostReport>(&bytes) {
                Ok(report) => {
                    swarm.remote.extend(report.processes.into_iter().map(|mut p| {
                        p.host = *host;
                        p
                    }));
                    if let Some(h) = swarm.hosts.get_mut(*host) {
                        h.namespace = Some(report.namespace);
                        h.reported = true;
                    }
                }
                Err(e) => tracing::warn!(host, error = %e, "the host's report of its processes cannot be read"),
            }
        }
    }
}

/// Offer each extra host of `placement` its share of run `run` (N = `robots` in `cells`
/// cells, the robots' spec `spec`), presenting `credentials`; an error names the host that did not take it and why.
pub(super) fn offer(
    placement: &Placement,
    credentials: &hosts::Credentials,
    run: &str,
    robots: u32,
    cells: u32,
    spec: &str,
) -> anyhow::Result<Remote> {
    let mut held = Vec::new();
    for host in 1..placement.hosts() {
        let Some(endpoint) = placement.endpoint(host) else { continue };
        let share = placement.robots_on(host);
        let what = || format!("host {host} (`--host {endpoint}={}`)", share.len());
        let session = hosts::session::open(&[], std::slice::from_ref(endpoint), credentials).with_context(what)?;
        let announced =
            hosts::session::announce(&session, run).map_err(|e| anyhow::anyhow!("cannot announce the run: {e}")).with_context(what)?;
        let reports =
            Reports::watch(&session, run, host).map_err(|e| anyhow::anyhow!("cannot watch for its report: {e}")).with_context(what)?;
        let offer = Offer::new(run, host, share.clone(), robots, cells, spec.to_string());
        hosts::offer::make(&session, &offer, PATIENCE).with_context(what)?;
        tracing::info!(host, %endpoint, robots = ?share, "the host took its share");
        held.push((host, session, announced, reports));
    }
    Ok(Remote { held })
}
