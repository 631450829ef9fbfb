//! Runs across machines, on one machine (feature `multi-host`): each extra host is a
//! `harness host` daemon in a mount namespace of its own with a private tmpfs on /dev/shm, so
//! no shared memory can pass between hosts; they reach each other over loopback TCP. A
//! split run must give the very files of the run on one host and of `--in-process`.
//!
//! The daemons are ended by the PIDs this test started; their namespaces and tmpfs go with
//! their last process.

use std::path::Path;
use std::time::Duration;

use gyreswarm_tests::{Namespace, Sandbox, Spawned, code, stderr};

const DEADLINE: Duration = Duration::from_secs(240);

/// A daemon in its own mount namespace, listening on a loopback port of its own.
struct Daemon {
    endpoint: String,
    process: Option<Spawned>,
}

impl Daemon {
    fn start(sandbox: &Sandbox) -> Daemon {
        assert!(is_root(), "the tests across hosts put each daemon in a mount namespace of its own, which needs root (CI runs as root)");
        let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free port").port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let mut cmd = std::process::Command::new("unshare");
        cmd.args(["--mount", "--propagation", "private", "--", "sh", "-c"])
            .arg(r#"mount -t tmpfs -o size=1g gyreswarm-host /dev/shm && exec "$0" host --listen "$1""#)
            .arg(gyreswarm_tests::bin("harness"))
            .arg(&endpoint)
            .current_dir(sandbox.path())
            .env("GYRESWARM_LOG", "warn");
        Daemon { endpoint, process: Some(sandbox.spawn(&mut cmd)) }
    }

    /// `--host` for `count` robots on this daemon.
    fn share(&self, count: u32) -> String {
        format!("{}={count}", self.endpoint)
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(p) = self.process.take() {
            // SIGTERM: the daemon ends every run's robots; the fixture kills it after 10 s.
            p.signal("TERM");
            let out = p.wait_output(Duration::from_secs(10));
            if !out.status.success() {
                eprintln!("daemon {}: {}\n{}", self.endpoint, out.status, String::from_utf8_lossy(&out.stderr));
            }
        }
    }
}

fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("Uid:")).map(|l| l.split_whitespace().nth(1) == Some("0")))
        .unwrap_or(false)
}

/// The run's files that must agree, with `summary.json`'s wall-clock figures blanked.
fn results(dir: &Path) -> Vec<(String, String)> {
    ["population.csv", "snapshots.csv", "positions_final.csv", "summary.json"]
        .iter()
        .map(|f| {
            let text = std::fs::read_to_string(dir.join(f)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(f).display()));
            let text = if *f == "summary.json" {
                let mut v: serde_json::Value = serde_json::from_str(&text).expect("summary.json");
                v["wall_s"] = serde_json::Value::Null;
                serde_json::to_string_pretty(&v).expect("json")
            } else {
                text
            };
            (f.to_string(), text)
        })
        .collect()
}

/// A scenario with cells whose members end up on every host, and message faults, which the
/// robots play wherever they run.
const RUN: &[&str] = &[
    "ring",
    "--robots",
    "60",
    "--set",
    "t_end=40",
    "--seed",
    "5",
    "--fault",
    "drop-bids:at=10:until=25:fraction=0.3:p=0.5",
    "--fault",
    "duplicate-bids:at=5:fraction=0.2",
];

fn run(sandbox: &Sandbox, out: &str, extra: &[String]) {
    let ns = Namespace::new();
    let mut cmd = sandbox.harness();
    cmd.args(["run"]).args(RUN).args(["--out", out, "--quiet", "--no-plot", "--namespace", ns.id()]).args(extra);
    let done = sandbox.run(&mut cmd, DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{out}: {}", stderr(&done));
    assert!(ns.files().is_empty(), "{out}: the run left shared memory: {:?}", ns.files());
}

#[test]
fn a_run_split_over_two_or_three_hosts_writes_the_files_of_one_host_and_of_in_process() {
    let sandbox = Sandbox::new();
    let (a, b) = (Daemon::start(&sandbox), Daemon::start(&sandbox));
    run(&sandbox, "one", &[]);
    run(&sandbox, "two", &["--host".into(), a.share(25)]);
    run(&sandbox, "three", &["--host".into(), a.share(20), "--host".into(), b.share(15)]);
    let mut cmd = sandbox.harness();
    cmd.args(["run"]).args(RUN).args(["--in-process", "--out", "ip", "--quiet", "--no-plot"]);
    assert_eq!(code(&sandbox.run(&mut cmd, DEADLINE).status), Some(0));
    let want = results(&sandbox.path().join("ip"));
    for run in ["one", "two", "three"] {
        for ((file, got), (_, expected)) in results(&sandbox.path().join(run)).iter().zip(&want) {
            assert!(got == expected, "run `{run}`: {file} differs from the in-process run's");
        }
    }
    // processes.json: every host, and every robot once, on the host the stated rule gives
    // (robots 0..25 here, 25..45 on the first daemon, 45..60 on the second).
    let processes = sandbox.json("three/processes.json");
    let hosts = processes["hosts"].as_array().expect("hosts");
    let ranges: Vec<(u64, u64)> =
        hosts.iter().map(|h| (h["robots"][0].as_u64().unwrap_or(99), h["robots"][1].as_u64().unwrap_or(99))).collect();
    assert_eq!(ranges, vec![(0, 25), (25, 45), (45, 60)]);
    assert!(hosts.iter().all(|h| h["reported"] == true && h["namespace"].is_string()), "{hosts:?}");
    assert_eq!(hosts[1]["endpoint"], a.endpoint.as_str());
    let list = processes["processes"].as_array().expect("processes");
    for robot in 0..60u64 {
        let on: Vec<u64> = list.iter().filter(|p| p["robot"].as_u64() == Some(robot)).filter_map(|p| p["host"].as_u64()).collect();
        let host = if robot < 25 {
            0
        } else if robot < 45 {
            1
        } else {
            2
        };
        assert_eq!(on, vec![host], "robot {robot}");
    }
    let daemons: Vec<u64> = list.iter().filter(|p| p["role"] == "daemon").filter_map(|p| p["host"].as_u64()).collect();
    assert_eq!(daemons, vec![1, 2]);
    assert!(list.iter().filter(|p| p["role"] == "agent").all(|p| p["exit"]["code"] == 0), "every robot ended cleanly");
}

#[test]
fn a_daemon_without_credentials_refuses_to_listen_beyond_loopback() {
    let sandbox = Sandbox::new();
    let out = sandbox.run(sandbox.harness().args(["host", "--listen", "tcp/0.0.0.0:7447"]), Duration::from_secs(30));
    assert_ne!(code(&out.status), Some(0));
    assert!(stderr(&out).contains("refusing to listen on `tcp/0.0.0.0:7447` without credentials"), "{}", stderr(&out));
    let out = sandbox.run(sandbox.harness().args(["run", "--in-process", "--host", "tcp/127.0.0.1:7447=5"]), Duration::from_secs(30));
    assert_ne!(code(&out.status), Some(0));
    assert!(stderr(&out).contains("cannot be used with"), "{}", stderr(&out));
}

#[test]
fn the_profile_runs_each_size_split_over_two_hosts_beside_one_host() {
    let sandbox = Sandbox::new();
    let mut cmd = sandbox.harness();
    cmd.args(["profile", "--robots", "20", "--ticks", "40", "--hosts", "2", "--out", "p", "--no-plot", "--format", "json"]);
    let out = sandbox.run(&mut cmd, DEADLINE);
    assert_eq!(code(&out.status), Some(0), "{}", stderr(&out));
    let profile = sandbox.json("p/profile.json");
    let split = &profile["rows"][0]["split"];
    assert_eq!(split["shares"], serde_json::json!([10, 10]));
    assert!(split["tick"]["count"].as_u64().is_some_and(|c| c >= 40), "{split}");
    assert!(split["host_link"]["count"].as_u64().is_some_and(|c| c >= 40), "a round trip per phase: {split}");
    // At least a host's answers, its gathering and its reply in every tick.
    assert!(split["traffic"]["messages_per_tick"].as_f64().is_some_and(|m| m >= 3.0), "{split}");
    assert!(sandbox.path().join("p/n20-hosts2/summary.json").exists());
}
