//! Runs across machines, on one machine (feature `multi-host`): each extra host is a
//! `harness host` daemon in a mount namespace of its own with a private tmpfs on /dev/shm, so
//! no shared memory can pass between hosts. A split run must give the very files of the run
//! on one host and of `--in-process`.
//!
//! A daemon as on a machine of its own (`Daemon::start`) is in a network namespace of its own
//! as well, joined to this one by a veth pair with addresses the test makes: it listens on its
//! end's address (not loopback, so it needs a shared secret or mutual TLS, which the test
//! makes too), and the harness reaches it there. Others listen on loopback (`start_shared`).
//!
//! The daemons are ended by the PIDs this test started; their mount namespaces and tmpfs go
//! with their last process, and each network namespace and veth pair is removed on drop
//! (also when the test fails).

use std::ffi::OsString;
use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use gyreswarm_tests::{Namespace, Sandbox, Spawned, code, stderr};

const DEADLINE: Duration = Duration::from_secs(240);

/// A network namespace joined to this one by a veth pair: `near` is this side's address,
/// `far` the namespace's (a /30 of 10.123.0.0/16 of its own). Removed on drop.
struct Net {
    ns: String,
    veth: String,
    near: String,
    far: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("cannot run `ip` (package iproute2): {e}"))?;
    if out.status.success() { Ok(()) } else { Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr))) }
}

impl Net {
    fn new() -> Net {
        assert!(is_root(), "the tests across network namespaces need root (CI runs as root)");
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let (pid, k) = (std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed));
        let block = (pid % 250, k % 60);
        let net = Net {
            ns: format!("gsnet{pid}x{k}"),
            veth: format!("gsv{pid}x{k}"),
            near: format!("10.123.{}.{}", block.0, 4 * block.1 + 1),
            far: format!("10.123.{}.{}", block.0, 4 * block.1 + 2),
        };
        let peer = format!("gsp{pid}x{k}");
        let (near, far) = (format!("{}/30", net.near), format!("{}/30", net.far));
        let made = ip(&["netns", "add", &net.ns])
            .and_then(|()| ip(&["link", "add", &net.veth, "type", "veth", "peer", "name", &peer]))
            .and_then(|()| ip(&["link", "set", &peer, "netns", &net.ns]))
            .and_then(|()| ip(&["addr", "add", &near, "dev", &net.veth]))
            .and_then(|()| ip(&["link", "set", &net.veth, "up"]))
            .and_then(|()| ip(&["-n", &net.ns, "addr", "add", &far, "dev", &peer]))
            .and_then(|()| ip(&["-n", &net.ns, "link", "set", &peer, "up"]))
            .and_then(|()| ip(&["-n", &net.ns, "link", "set", "lo", "up"]));
        // On failure the drop removes what was made.
        made.unwrap_or_else(|e| panic!("cannot make the network namespace: {e}"));
        net
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        // Removing the namespace removes its end of the pair, and with it this one.
        let _ = ip(&["netns", "del", &self.ns]);
        let _ = ip(&["link", "del", &self.veth]);
    }
}

/// A daemon in its own mount namespace (and, with a `Net`, its own network namespace),
/// listening on a port of its own.
struct Daemon {
    endpoint: String,
    process: Option<Spawned>,
    /// Its network namespace, where it made its own (removed after the daemon has ended).
    net: Option<Net>,
}

/// The shared secret of the sandbox's daemons (made at the first call).
fn secret(sandbox: &Sandbox) -> std::path::PathBuf {
    let path = sandbox.path().join("daemons-secret");
    if !path.exists() {
        hosts::credentials::testing::secret(&path);
    }
    path
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free port").port()
}

impl Daemon {
    /// A daemon as on a machine of its own: its own mount namespace (a private /dev/shm) and
    /// network namespace, listening on its end of a veth pair with the sandbox's secret
    /// (`secret`), which every run that uses it presents.
    fn start(sandbox: &Sandbox) -> Daemon {
        let net = Net::new();
        let endpoint = format!("tcp/{}:7447", net.far);
        let mut daemon = Daemon::start_at(sandbox, Some(&net), &endpoint, &args(&[&"--secret", &secret(sandbox)]));
        daemon.net = Some(net);
        daemon
    }

    /// A daemon listening on `endpoint`, inside `net` if given, with the extra arguments
    /// `extra` (its credentials).
    fn start_at(sandbox: &Sandbox, net: Option<&Net>, endpoint: &str, extra: &[OsString]) -> Daemon {
        assert!(is_root(), "the tests across hosts put each daemon in a mount namespace of its own, which needs root (CI runs as root)");
        let mut cmd = match net {
            Some(net) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", &net.ns, "unshare"]);
                c
            }
            None => Command::new("unshare"),
        };
        cmd.args(["--mount", "--propagation", "private", "--", "sh", "-c"])
            .arg(r#"mount -t tmpfs -o size=1g gyreswarm-host /dev/shm && exec "$0" host --listen "$@""#)
            .arg(gyreswarm_tests::bin("harness"))
            .arg(endpoint)
            .args(extra)
            .current_dir(sandbox.path())
            .env("GYRESWARM_LOG", "warn");
        Daemon { endpoint: endpoint.to_string(), process: Some(sandbox.spawn(&mut cmd)), net: None }
    }

    /// A daemon on loopback without a mount namespace, its robots' shared memory in `shm`
    /// (where the test sees what it leaves).
    fn start_shared(sandbox: &Sandbox, shm: &Path) -> Daemon {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let mut cmd = sandbox.harness();
        cmd.args(["host", "--listen", &endpoint, "--shm"]).arg(shm);
        Daemon { endpoint, process: Some(sandbox.spawn(&mut cmd)), net: None }
    }

    /// Wait for a daemon that is to end by itself, and take what it said.
    fn wait(mut self) -> std::process::Output {
        self.process.take().expect("running").wait_output(Duration::from_secs(30))
    }

    /// End the daemon (SIGTERM) and take what it said.
    fn stop(mut self) -> std::process::Output {
        let p = self.process.take().expect("running");
        p.signal("TERM");
        p.wait_output(Duration::from_secs(10))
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

/// The run's files that must agree (`summary.json` without its wall-clock figure).
fn results(dir: &Path) -> Vec<(String, String)> {
    gyreswarm_tests::result_files(dir)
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

fn run<S: AsRef<std::ffi::OsStr>>(sandbox: &Sandbox, out: &str, extra: &[S]) {
    let done = try_run(sandbox, out, extra);
    assert_eq!(code(&done.status), Some(0), "{out}: {}", stderr(&done));
}

fn try_run<S: AsRef<std::ffi::OsStr>>(sandbox: &Sandbox, out: &str, extra: &[S]) -> std::process::Output {
    let ns = Namespace::new();
    let mut cmd = sandbox.harness();
    cmd.args(["run"]).args(RUN).args(["--out", out, "--quiet", "--no-plot", "--namespace", ns.id()]).args(extra);
    let done = sandbox.run(&mut cmd, DEADLINE);
    assert!(ns.files().is_empty(), "{out}: the run left shared memory: {:?}", ns.files());
    done
}

/// The in-process run of `RUN` into `ip`, and its files.
fn in_process(sandbox: &Sandbox) -> Vec<(String, String)> {
    let mut cmd = sandbox.harness();
    cmd.args(["run"]).args(RUN).args(["--in-process", "--out", "ip", "--quiet", "--no-plot"]);
    assert_eq!(code(&sandbox.run(&mut cmd, DEADLINE).status), Some(0));
    results(&sandbox.path().join("ip"))
}

fn assert_same(sandbox: &Sandbox, run: &str, want: &[(String, String)]) {
    for ((file, got), (_, expected)) in results(&sandbox.path().join(run)).iter().zip(want) {
        assert!(got == expected, "run `{run}`: {file} differs from the in-process run's");
    }
}

fn args(list: &[&dyn AsRef<std::ffi::OsStr>]) -> Vec<OsString> {
    list.iter().map(|a| a.as_ref().to_os_string()).collect()
}

#[test]
fn a_run_split_over_two_or_three_hosts_writes_the_files_of_one_host_and_of_in_process() {
    let sandbox = Sandbox::new();
    // Each extra host as on a machine of its own (mount and network namespaces, the secret).
    let (a, b) = (Daemon::start(&sandbox), Daemon::start(&sandbox));
    let key = secret(&sandbox);
    run::<&str>(&sandbox, "one", &[]);
    run(&sandbox, "two", &args(&[&"--host", &a.share(25), &"--secret", &key]));
    run(&sandbox, "three", &args(&[&"--host", &a.share(20), &"--host", &b.share(15), &"--secret", &key]));
    let want = in_process(&sandbox);
    for run in ["one", "two", "three"] {
        assert_same(&sandbox, run, &want);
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
    // Host faults need hosts: in-process there are none, and a run on one machine has none.
    let out = sandbox.run(sandbox.harness().args(["run", "--in-process", "--fault", "host-kill:at=1:host=1"]), Duration::from_secs(30));
    assert_ne!(code(&out.status), Some(0));
    assert!(stderr(&out).contains("an in-process run has no hosts"), "{}", stderr(&out));
    assert!(!sandbox.path().join("runs").exists(), "nothing was written");
    let out = sandbox.run(sandbox.harness().args(["run", "--fault", "host-kill:at=1:host=1", "--out", "x"]), Duration::from_secs(30));
    assert_ne!(code(&out.status), Some(0));
    assert!(stderr(&out).contains("names host 1, but this run has 0 extra host(s)"), "{}", stderr(&out));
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
    // At least a host's answers (which ask it to gather the replies) and its reply in every
    // tick.
    assert!(split["traffic"]["messages_per_tick"].as_f64().is_some_and(|m| m >= 2.0), "{split}");
    assert!(sandbox.path().join("p/n20-hosts2/summary.json").exists());
}

#[test]
fn across_network_namespaces_a_daemon_takes_only_runs_that_present_its_shared_secret() {
    let sandbox = Sandbox::new();
    let net = Net::new();
    let endpoint = format!("tcp/{}:{}", net.far, free_port());
    // Beyond loopback, without credentials: refused.
    let bare = Daemon::start_at(&sandbox, Some(&net), &endpoint, &[]).wait();
    assert_ne!(code(&bare.status), Some(0));
    assert!(stderr(&bare).contains(&format!("refusing to listen on `{endpoint}` without credentials")), "{}", stderr(&bare));
    let secret = sandbox.path().join("secret");
    hosts::credentials::testing::secret(&secret);
    let other = sandbox.path().join("other-secret");
    hosts::credentials::testing::secret(&other);
    let daemon = Daemon::start_at(&sandbox, Some(&net), &endpoint, &args(&[&"--secret", &secret]));
    let share = daemon.share(25);
    // Without the secret, and with another one: no daemon answers, and the run says what to check.
    for (out, extra) in [("none", args(&[&"--host", &share])), ("other", args(&[&"--host", &share, &"--secret", &other]))] {
        let refused = try_run(&sandbox, out, &extra);
        assert_ne!(code(&refused.status), Some(0), "{out}: a run without the daemon's secret must fail");
        assert!(stderr(&refused).contains("no host daemon answered") && stderr(&refused).contains("--secret"), "{}", stderr(&refused));
    }
    run(&sandbox, "two", &args(&[&"--host", &share, &"--secret", &secret]));
    assert_same(&sandbox, "two", &in_process(&sandbox));
    let said = stderr(&daemon.stop());
    assert!(said.contains(&format!("from {}: refused a connection: it presented no shared secret", net.near)), "{said}");
    assert!(said.contains("refused a connection: it presented another shared secret"), "{said}");
}

#[test]
fn across_network_namespaces_mutual_tls_lets_in_only_certificates_of_the_daemons_ca() {
    let sandbox = Sandbox::new();
    let net = Net::new();
    let ours = hosts::credentials::testing::pki(&sandbox.path().join("pki"), &["daemon", "harness"], &[&net.far, &net.near]);
    let theirs = hosts::credentials::testing::pki(&sandbox.path().join("stranger-pki"), &["harness"], &[&net.near]);
    let tls = |t: &hosts::credentials::Tls, ca: &Path| args(&[&"--tls-cert", &t.cert, &"--tls-key", &t.key, &"--tls-ca", &ca]);
    let endpoint = format!("tls/{}:{}", net.far, free_port());
    let daemon = Daemon::start_at(&sandbox, Some(&net), &endpoint, &tls(&ours[0], &ours[0].ca));
    let share = daemon.share(25);
    // A certificate another CA signed (though it trusts the daemon's): refused.
    let mut stranger = args(&[&"--host", &share]);
    stranger.extend(tls(&theirs[0], &ours[0].ca));
    let refused = try_run(&sandbox, "stranger", &stranger);
    assert_ne!(code(&refused.status), Some(0), "a certificate of another CA must not get in");
    assert!(stderr(&refused).contains("no host daemon answered"), "{}", stderr(&refused));
    let mut ok = args(&[&"--host", &share]);
    ok.extend(tls(&ours[1], &ours[1].ca));
    run(&sandbox, "two", &ok);
    assert_same(&sandbox, "two", &in_process(&sandbox));
    let said = stderr(&daemon.stop());
    assert!(said.contains("refused a connection: the TLS handshake failed"), "{said}");
}

/// `summary.json` without what the wall clock decides (run time, detection times) and with
/// each fault's kind left out, so a host-kill's summary compares with its robots' kill's.
fn summary_but_clocks_and_kinds(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("summary.json");
    v["wall_s"] = serde_json::Value::Null;
    for lost in v["lost"].as_array_mut().expect("lost") {
        lost["detected_ms"] = serde_json::Value::Null;
    }
    for fault in v["faults"].as_array_mut().expect("faults") {
        fault["detection_ms"] = serde_json::Value::Null;
        fault["kind"] = serde_json::Value::Null;
    }
    v
}

#[test]
fn a_killed_host_loses_its_robots_as_a_kill_of_them_on_one_host_and_the_run_goes_on() {
    let sandbox = Sandbox::new();
    let shm = sandbox.path().join("shm");
    std::fs::create_dir(&shm).expect("the daemon's shm directory");
    let daemon = Daemon::start_shared(&sandbox, &shm);
    // Robots 45..60 run on the daemon's host.
    let robots: Vec<String> = (45..60).map(|r| r.to_string()).collect();
    run(&sandbox, "one", &["--fault".to_string(), format!("kill:at=20:robots={}", robots.join(","))]);
    run(&sandbox, "two", &["--fault".to_string(), "host-kill:at=20:host=1".into(), "--host".into(), daemon.share(15)]);
    let died = daemon.wait();
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(died.status.signal(), Some(9), "the daemon died of SIGKILL: {}", stderr(&died));
    for f in ["population.csv", "snapshots.csv", "positions_final.csv"] {
        assert!(
            sandbox.read(format!("one/{f}")) == sandbox.read(format!("two/{f}")),
            "{f} differs from the run that killed the same robots"
        );
    }
    assert_eq!(summary_but_clocks_and_kinds(&sandbox.path().join("one")), summary_but_clocks_and_kinds(&sandbox.path().join("two")));
    let summary = sandbox.json("two/summary.json");
    let fault = summary["faults"].as_array().expect("faults").iter().find(|f| f["kind"] == "host-kill").expect("the host-kill's record");
    assert_eq!(fault["robots"], serde_json::json!((45..60).collect::<Vec<u32>>()));
    let detections = fault["detection_ms"].as_array().expect("detection_ms");
    assert!(detections.len() == 15 && detections.iter().all(|d| d.as_f64().is_some_and(|ms| ms >= 0.0)), "{fault}");
    let lost: Vec<u64> = summary["lost"].as_array().expect("lost").iter().filter_map(|l| l["robot"].as_u64()).collect();
    assert_eq!(lost, (45..60).collect::<Vec<u64>>());
    // The killed host reported nothing; the run finished and said so.
    let processes = sandbox.json("two/processes.json");
    assert_eq!(processes["hosts"][1]["reported"], false);
    assert_eq!(summary["status"], "completed");
    // What the dead daemon's share left on its machine, `harness clean` there removes.
    let left = || std::fs::read_dir(&shm).map(|d| d.count()).unwrap_or(0);
    assert!(left() > 0, "a killed daemon leaves its share's shared memory, as a crash would");
    let cleaned = sandbox.run(sandbox.harness().args(["clean", "--shm"]).arg(&shm), Duration::from_secs(30));
    assert_eq!(code(&cleaned.status), Some(0), "{}", stderr(&cleaned));
    assert_eq!(left(), 0, "harness clean removed it: {}", gyreswarm_tests::stdout(&cleaned));
}

/// The robots and their misses (from the fault to the end of the run) of the `nth` fault of
/// kind `kind` in the run's summary (which lists them in the order they happened).
fn fault_misses(sandbox: &Sandbox, run: &str, kind: &str, nth: usize) -> (Vec<u64>, Vec<u64>) {
    let summary = sandbox.json(format!("{run}/summary.json"));
    let faults = summary["faults"].as_array().expect("faults");
    let fault = faults.iter().filter(|f| f["kind"] == kind).nth(nth).unwrap_or_else(|| panic!("{run}: no {kind} number {nth}"));
    let list = |key: &str| fault[key].as_array().map(|a| a.iter().filter_map(serde_json::Value::as_u64).collect()).unwrap_or_default();
    (list("robots"), list("misses"))
}

#[test]
fn a_partitioned_host_misses_its_ticks_and_heals_the_same_whichever_hosts_the_others_run_on() {
    let sandbox = Sandbox::new();
    let (a, b) = (Daemon::start(&sandbox), Daemon::start(&sandbox));
    // Robots 45..60 are cut off over ticks 150..200, and from tick 350 to the end: on the
    // first extra host of two, and on the second of three.
    let cut = |host: u32| {
        vec![
            "--fault".to_string(),
            format!("host-partition:at=15:until=20:host={host}"),
            "--fault".into(),
            format!("host-partition:at=35:host={host}"),
        ]
    };
    let key = secret(&sandbox).display().to_string();
    run(&sandbox, "two", &[cut(1), vec!["--host".into(), a.share(15), "--secret".into(), key.clone()]].concat());
    let three = vec!["--host".into(), a.share(20), "--host".into(), b.share(15), "--secret".into(), key];
    run(&sandbox, "three", &[cut(2), three].concat());
    let two = results(&sandbox.path().join("two"));
    for ((file, got), (_, want)) in results(&sandbox.path().join("three")).iter().zip(&two) {
        assert!(got == want, "{file} of the partition on three hosts differs from the one on two");
    }
    // Each robot of the host missed every tick it was cut off for, and came back.
    let cut_robots: Vec<u64> = (45..60).collect();
    assert_eq!(fault_misses(&sandbox, "two", "host-partition", 0), (cut_robots.clone(), vec![100; 15]));
    assert_eq!(fault_misses(&sandbox, "two", "host-partition", 1), (cut_robots, vec![50; 15]));
    assert_eq!(sandbox.json("two/summary.json")["status"], "completed");
    // The cut made a difference.
    assert!(two[0].1 != in_process(&sandbox)[0].1, "population.csv is that of the run without the partition");
}

#[test]
fn a_delayed_host_takes_its_delay_longer_each_way_and_past_the_deadline_its_robots_miss() {
    let sandbox = Sandbox::new();
    let daemon = Daemon::start(&sandbox);
    // 3 ms each way for the whole run: well within the deadline, so the same files.
    let key = secret(&sandbox).display().to_string();
    run(
        &sandbox,
        "slow",
        &["--fault".into(), "host-delay:at=0:host=1:ms=3".into(), "--host".to_string(), daemon.share(15), "--secret".into(), key.clone()],
    );
    let want = in_process(&sandbox);
    for ((file, got), (_, expected)) in results(&sandbox.path().join("slow")).iter().zip(&want).take(3) {
        assert!(got == expected, "{file} of a run with a small host delay differs from the in-process run's");
    }
    let latency = sandbox.json("slow/latency.json");
    let round = latency["hops"]["host_round"]["p50_us"].as_f64().expect("host_round p50");
    assert!(round >= 6000.0, "a round trip to the delayed host takes at least 2 x 3 ms: p50 {round} us");
    // 400 ms each way against a 100 ms deadline over ticks 50..60: the host's robots miss
    // (for as many ticks as the world runs meanwhile without them: that depends on the
    // machine's speed), the run goes on, and at its end they hear `Stop` and exit cleanly.
    let late = [
        "--deadline-ms".to_string(),
        "100".into(),
        "--fault".into(),
        "host-delay:at=5:until=6:host=1:ms=400".into(),
        "--host".into(),
        daemon.share(15),
        "--secret".into(),
        key,
    ];
    run(&sandbox, "late", &late);
    let (robots, misses) = fault_misses(&sandbox, "late", "host-delay", 0);
    assert_eq!(robots, (45..60).collect::<Vec<u64>>());
    assert!(misses.iter().all(|&m| m > 0), "each delayed robot missed ticks: {misses:?}");
    assert_eq!(sandbox.json("late/summary.json")["status"], "completed");
    let processes = sandbox.json("late/processes.json");
    let remote: Vec<&serde_json::Value> =
        processes["processes"].as_array().expect("processes").iter().filter(|p| p["host"] == 1 && p["robot"].is_u64()).collect();
    assert_eq!(remote.len(), 15);
    assert!(remote.iter().all(|p| p["exit"]["code"] == 0), "the delayed host's robots exit cleanly at the end: {remote:?}");
}

/// Whether process `pid` has ended (gone, or a zombie not yet reaped).
fn ended(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map_or(true, |s| s.rsplit_once(") ").is_some_and(|(_, rest)| rest.starts_with('Z')))
}

#[test]
fn a_daemon_whose_harness_freezes_ends_its_robots_within_about_a_second() {
    let sandbox = Sandbox::new();
    let shm = sandbox.path().join("shm");
    std::fs::create_dir(&shm).expect("the daemon's shm directory");
    let daemon = Daemon::start_shared(&sandbox, &shm);
    let ns = Namespace::new();
    let mut cmd = sandbox.harness();
    cmd.args(["run", "ring", "--robots", "20", "--set", "t_end=100000", "--seed", "5", "--out", "frozen", "--quiet", "--no-plot"]).args([
        "--namespace",
        ns.id(),
        "--host",
        &daemon.share(10),
    ]);
    let harness = sandbox.spawn(&mut cmd);
    // The share's robots run: their pids are on record, and the run has ticks.
    let robots = || -> Vec<u32> {
        let Ok(dirs) = std::fs::read_dir(&shm) else { return Vec::new() };
        let pids = dirs.flatten().find_map(|d| std::fs::read_to_string(d.path().join("pids")).ok()).unwrap_or_default();
        pids.lines().filter_map(|l| l.trim().parse().ok()).collect()
    };
    let ticking = || std::fs::read_to_string(sandbox.path().join("frozen/population.csv")).is_ok_and(|p| p.lines().count() > 3);
    assert!(
        gyreswarm_tests::wait_until(Duration::from_secs(120), || robots().iter().filter(|&&p| !ended(p)).count() >= 10 && ticking()),
        "the run never got going"
    );
    let pids = robots();
    harness.signal("STOP");
    let frozen = std::time::Instant::now();
    let gone = gyreswarm_tests::wait_until(Duration::from_secs(20), || pids.iter().all(|&p| ended(p)));
    let took = frozen.elapsed();
    harness.signal("CONT");
    harness.signal("INT");
    let out = harness.wait_output(Duration::from_secs(60));
    assert!(gone, "the daemon's robots still run 20 s after their harness froze");
    eprintln!("the daemon ended its robots {} ms after its harness froze", took.as_millis());
    assert!(took < Duration::from_millis(2500), "the daemon took {took:?} to end its robots (about 1 s is the aim)");
    assert!(ns.files().is_empty(), "the run left shared memory: {:?}: {}", ns.files(), stderr(&out));
    let said = daemon.stop();
    assert!(gyreswarm_tests::stdout(&said).contains("its harness is gone"), "{}", gyreswarm_tests::stdout(&said));
    assert_eq!(std::fs::read_dir(&shm).map(|d| d.count()).unwrap_or(0), 0, "the share's namespace is removed");
}

#[test]
fn process_faults_on_a_hosts_robots_are_carried_out_by_its_daemon_as_on_one_host() {
    let sandbox = Sandbox::new();
    let daemon = Daemon::start(&sandbox);
    let key = secret(&sandbox).display().to_string();
    // Robots 45..60 run on the daemon's host: 50 and 51 are killed there (10 here), 55 leaves.
    let faults = ["--fault", "kill:at=12:robots=10,50,51", "--fault", "exit:at=18:robots=55"].map(String::from);
    run(&sandbox, "one", &faults);
    run(&sandbox, "two", &[&faults[..], &["--host".into(), daemon.share(15), "--secret".into(), key.clone()]].concat());
    for f in ["population.csv", "snapshots.csv", "positions_final.csv"] {
        assert!(sandbox.read(format!("one/{f}")) == sandbox.read(format!("two/{f}")), "{f} differs from the faults on one host");
    }
    assert_eq!(summary_but_clocks_and_kinds(&sandbox.path().join("one")), summary_but_clocks_and_kinds(&sandbox.path().join("two")));
    let lost: Vec<u64> =
        sandbox.json("two/summary.json")["lost"].as_array().expect("lost").iter().filter_map(|l| l["robot"].as_u64()).collect();
    assert_eq!(lost, [10, 50, 51, 55]);
    let processes = sandbox.json("two/processes.json");
    let of = |robot: u64| -> Vec<serde_json::Value> {
        processes["processes"].as_array().expect("processes").iter().filter(|p| p["robot"] == robot).cloned().collect()
    };
    assert!(of(50)[0]["host"] == 1 && of(50)[0]["exit"]["signal"] == 9, "{:?}", of(50));
    assert!(of(55)[0]["host"] == 1 && of(55)[0]["exit"]["code"] == 0, "{:?}", of(55));
    // A restart and a stall there: the restarted robot rejoins with a new process.
    let later = ["--fault", "restart:at=10:robots=52:for=1", "--fault", "stall:at=20:robots=53:for=1"].map(String::from);
    run(&sandbox, "three", &[&later[..], &["--host".into(), daemon.share(15), "--secret".into(), key]].concat());
    let summary = sandbox.json("three/summary.json");
    let back = summary["lost"].as_array().expect("lost").iter().find(|l| l["robot"] == 52).cloned().unwrap_or_default();
    assert!(back["rejoined_tick"].is_u64(), "robot 52 rejoined: {summary}");
    let stall = summary["faults"].as_array().expect("faults").iter().find(|f| f["kind"] == "stall").cloned().unwrap_or_default();
    assert!(stall["injected"] == true && stall["robots"] == serde_json::json!([53]), "{stall}");
    let processes = sandbox.json("three/processes.json");
    let of_52: Vec<&serde_json::Value> =
        processes["processes"].as_array().expect("processes").iter().filter(|p| p["robot"] == 52).collect();
    assert!(of_52.len() == 2 && of_52.iter().all(|p| p["host"] == 1), "two processes of robot 52 on host 1: {of_52:?}");
}
