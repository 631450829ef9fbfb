//! The world against a robot that breaks every rule: unknown message kinds, commands for the
//! wrong tick or the wrong robot, non-finite commands. The run must complete (a watchdog
//! stops it if it does not) with the honest robot served every tick, the rogue's ticks
//! counted as misses, its non-finite command quarantining only its own vehicle, and no panic.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use cellbus::RobotId;
use cellbus::ipc::WorldLink;
use cellbus::ipc::wire::WireCommand;
use cellbus::ipc::{RobotLink, RunNamespace, ToRobotKind, ToWorldKind, ToWorldWire};
use cellbus::protocol::PROTOCOL_VERSION;
use scenario::{Overrides, resolve};
use world_process::control::Report;
use world_process::driver::{Deadlines, Host, Injection, run_world};

/// How long the run may take before the watchdog stops it and the test fails. A watchdog, not a
/// claim about speed: the run's speed is `harness bench`'s and `harness profile`'s.
const WATCHDOG: Duration = Duration::from_secs(120);

/// A harness that only listens.
struct Quiet;

impl Host<WorldLink> for Quiet {
    fn report(&mut self, _: Report) {}
    fn inject(&mut self, _: &mut WorldLink, _: &Injection) -> Option<Vec<RobotId>> {
        None
    }
}

/// Removes the namespace however the test ends.
struct Cleanup(RunNamespace);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = self.0.remove();
    }
}

/// Robot 1: says hello, then answers every sample with something wrong, in turn.
fn rogue(ns: &RunNamespace, stop: &AtomicBool) {
    let mut link = RobotLink::open(ns, RobotId(1)).expect("rogue link");
    let command = |tick: u64, robot: u32, u: [f64; 2]| WireCommand { tick, sent_ns: 0, robot, mode: 1, u };
    let wire = |kind: ToWorldKind, command: WireCommand| ToWorldWire {
        kind: kind as u32,
        pid: std::process::id(),
        version: PROTOCOL_VERSION,
        _pad: 0,
        command,
    };
    link.send_wire(wire(ToWorldKind::Hello, command(0, 1, [0.0; 2])));
    let until = Instant::now() + Duration::from_secs(60);
    for k in 0u64.. {
        if Instant::now() > until {
            return;
        }
        let Ok(msg) = link.recv(Duration::from_millis(500), stop, || true) else { return };
        let tick = msg.sample.tick;
        let reply = match (msg.kind(), k % 5) {
            (Some(ToRobotKind::Stop), _) => return,
            (_, 0) => ToWorldWire { kind: 99, ..wire(ToWorldKind::Command, command(tick, 1, [0.0; 2])) },
            (_, 1) => wire(ToWorldKind::Command, command(tick + 5, 1, [1.0; 2])),
            (_, 2) => wire(ToWorldKind::Command, command(tick, 7, [1.0; 2])),
            (_, 3) => wire(ToWorldKind::Ready, command(tick.wrapping_sub(3), 1, [0.0; 2])),
            _ => wire(ToWorldKind::Command, command(tick, 1, [f64::NAN, f64::INFINITY])),
        };
        link.send_wire(reply);
    }
}

#[test]
fn a_rogue_robot_costs_only_its_own_ticks_and_never_stalls_or_crashes_the_world() {
    let dir = tempfile::tempdir().expect("tempdir");
    let resolved =
        resolve(Some("ring"), &Overrides { robots: Some(2), set: vec!["t_end=3".into()], ..Overrides::default() }).expect("scenario");
    let scenario = resolved.scenario;
    let ns = RunNamespace::new(&format!("rogue{}", std::process::id()), 2, 16);
    let _ = ns.remove();
    ns.create_root().expect("root");
    let cleanup = Cleanup(ns.clone());
    // The honest robot is the real agent, in a thread, from the spec the harness would write.
    let spec = agent::spec::AgentSpec {
        robots: 2,
        control_dt: scenario.physics.control_dt(),
        controller: scenario.controller.clone(),
        auctions: true,
        cols: scenario.flow.cols,
        rows: scenario.flow.rows,
        bounds: scenario.flow.bounds(),
        cells: scenario.flow.cells.clone(),
        desired: scenario.setup().expect("setup").desired.to_vec(),
        targets: Vec::new(),
        message_faults: Default::default(),
        profile: false,
        record: None,
        namespace: ns.id.clone(),
        shm: ns.shm.clone(),
        set_wait_ms: 50,
        patience_ms: 500,
    };
    let spec_path = ns.root().join("agent.json");
    spec.write(&spec_path).expect("spec");

    let stop = AtomicBool::new(false);
    let (done, finished) = mpsc::channel::<()>();
    let result = std::thread::scope(|scope| {
        // The watchdog: a run that does not end is stopped, so the test fails instead of hanging.
        let stop_ref = &stop;
        scope.spawn(move || {
            if finished.recv_timeout(WATCHDOG) == Err(mpsc::RecvTimeoutError::Timeout) {
                stop_ref.store(true, Ordering::Relaxed);
                panic!("watchdog: the run did not end within {WATCHDOG:?}");
            }
        });
        let world = scope.spawn(|| {
            let deadlines = Deadlines { connect: Duration::from_secs(20), command: Duration::from_millis(100), hung_after: 0 };
            let out = run_world(&scenario, "ring", &dir.path().join("r"), &ns, deadlines, None, &stop, &mut Quiet);
            stop.store(true, Ordering::Relaxed);
            out
        });
        // The robots open the services once the world has made them.
        std::thread::sleep(Duration::from_millis(300));
        scope.spawn(|| agent::process::run(&spec_path, RobotId(0), None, &stop));
        scope.spawn(|| rogue(&ns, &stop));
        let result = world.join();
        // Also after a panic of the world's: the robots stop, and so does the watchdog.
        stop.store(true, Ordering::Relaxed);
        drop(done);
        result
    });
    drop(cleanup);
    let (summary, stats) = result.expect("the world panicked").expect("the world failed");
    assert_eq!(summary.status, scenario::record::Status::Completed);
    assert_eq!(summary.ticks, 30);
    // Robot 1's one usable-looking command was non-finite: its vehicle, and only it, is
    // quarantined; every other reply of its was ignored as a miss.
    assert_eq!(summary.quarantined.iter().map(|q| q.robot.0).collect::<Vec<_>>(), [1]);
    assert!(stats.misses >= 10, "only {} misses", stats.misses);
}

#[test]
fn a_robot_of_another_protocol_version_is_refused_naming_both_versions() {
    let dir = tempfile::tempdir().expect("tempdir");
    let resolved =
        resolve(Some("ring"), &Overrides { robots: Some(1), set: vec!["t_end=1".into()], ..Overrides::default() }).expect("scenario");
    let ns = RunNamespace::new(&format!("version{}", std::process::id()), 1, 16);
    let _ = ns.remove();
    ns.create_root().expect("root");
    let cleanup = Cleanup(ns.clone());
    let stop = AtomicBool::new(false);
    let result = std::thread::scope(|scope| {
        let world = scope.spawn(|| {
            // The connect deadline is a watchdog: the old robot says hello at once.
            let deadlines = Deadlines { connect: Duration::from_secs(60), command: Duration::from_millis(100), hung_after: 0 };
            run_world(&resolved.scenario, "ring", &dir.path().join("r"), &ns, deadlines, None, &stop, &mut Quiet)
        });
        std::thread::sleep(Duration::from_millis(300));
        let mut link = RobotLink::open(&ns, RobotId(0)).expect("link");
        let hello = WireCommand { tick: 0, sent_ns: 0, robot: 0, mode: 0, u: [0.0; 2] };
        let old = ToWorldWire {
            kind: ToWorldKind::Hello as u32,
            pid: std::process::id(),
            version: PROTOCOL_VERSION - 1,
            _pad: 0,
            command: hello,
        };
        link.send_wire(old);
        world.join()
    });
    drop(cleanup);
    let error = result.expect("the world panicked").expect_err("the world must refuse the robot");
    let text = error.to_string();
    assert!(text.contains(&format!("version {}", PROTOCOL_VERSION - 1)) && text.contains(&format!("speaks {PROTOCOL_VERSION}")), "{text}");
}
