//! The live view (`harness run --view`, `harness view RUN_DIR`) in a real headless Chromium
//! (Debian's package, installed by the fixture when missing): the page loads, draws every
//! robot, and updates while the run goes (its status element, read from the DOM Chromium
//! dumps after the page's scripts ran, and two screenshots taken apart, which differ); in
//! process and multi-process, and a finished run played back from its files. A screenshot is
//! kept in `target/<profile>/view-live.png`.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

use gyreswarm_tests::{Namespace, Sandbox, code, stderr};

const DEADLINE: Duration = Duration::from_secs(300);

/// A port free now on loopback.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map(|a| a.port()).expect("a free port")
}

/// `GET path` from the harness's server on `port`: the body, or None if it does not answer.
fn get(port: u16, path: &str) -> Option<String> {
    let mut s = TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(s, "GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n").ok()?;
    let mut text = String::new();
    s.read_to_string(&mut text).ok()?;
    text.split_once("\r\n\r\n").map(|(_, body)| body.to_string())
}

/// What the page says of itself once its scripts ran for about `ms` of (virtual) time: the
/// status element's `data-*` attributes.
fn status(sb: &Sandbox, port: u16, ms: u32) -> std::collections::BTreeMap<String, String> {
    let mut cmd = std::process::Command::new(gyreswarm_tests::chromium());
    cmd.args(["--headless", "--no-sandbox", "--disable-gpu", "--dump-dom"])
        .arg(format!("--virtual-time-budget={ms}"))
        .arg(format!("http://127.0.0.1:{port}/"));
    let done = sb.run(&mut cmd, DEADLINE);
    let dom = String::from_utf8_lossy(&done.stdout).into_owned();
    let line = dom.lines().find(|l| l.contains("id=\"status\"")).unwrap_or_else(|| panic!("no status element in the page: {dom}"));
    line.split_whitespace()
        .filter_map(|w| w.strip_prefix("data-"))
        .filter_map(|w| w.split_once('='))
        .map(|(k, v)| (k.to_string(), v.trim_matches(|c| c == '"' || c == '>').split('"').next().unwrap_or("").to_string()))
        .collect()
}

/// A screenshot of the page, as PNG bytes.
fn screenshot(sb: &Sandbox, port: u16, name: &str) -> Vec<u8> {
    let path = sb.path().join(name);
    let mut cmd = std::process::Command::new(gyreswarm_tests::chromium());
    cmd.args(["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--window-size=1150,760", "--virtual-time-budget=1500"])
        .arg(format!("--screenshot={}", path.display()))
        .arg(format!("http://127.0.0.1:{port}/"));
    let done = sb.run(&mut cmd, DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{}", stderr(&done));
    std::fs::read(&path).unwrap_or_else(|e| panic!("no screenshot {}: {e}", path.display()))
}

fn number(s: &std::collections::BTreeMap<String, String>, key: &str) -> i64 {
    s.get(key).and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("no number `{key}` in {s:?}"))
}

/// Wait until the view at `port` has a state of the run.
fn wait_for_view(port: u16) {
    let up =
        gyreswarm_tests::wait_until(Duration::from_secs(60), || get(port, "/updates?since=0").is_some_and(|b| b.contains("\"latest\":{")));
    assert!(up, "the view at port {port} never had a state");
}

#[test]
fn the_live_view_draws_every_robot_and_updates_while_an_in_process_run_goes() {
    let sb = Sandbox::new();
    let port = free_port();
    let mut cmd = sb.harness();
    cmd.args([
        "run",
        "ring",
        "--in-process",
        "--robots",
        "40",
        "--set",
        "t_end=100",
        "--pace",
        "10",
        "--quiet",
        "--no-plot",
        "--out",
        "live",
    ])
    .arg(format!("--view=127.0.0.1:{port}"));
    let run = sb.spawn(&mut cmd);
    wait_for_view(port);
    let meta = get(port, "/meta").expect("meta");
    assert!(meta.contains("\"robots\":40") && meta.contains("\"live\":true"), "{meta}");
    let first = status(&sb, port, 1000);
    assert_eq!(number(&first, "robots"), 40, "{first:?}");
    assert_eq!(number(&first, "drawn"), 40, "every robot drawn: {first:?}");
    let shot = screenshot(&sb, port, "first.png");
    std::thread::sleep(Duration::from_millis(1500));
    let second = status(&sb, port, 1000);
    assert!(number(&second, "tick") > number(&first, "tick"), "the page updates as the run goes: {first:?} then {second:?}");
    assert!(number(&second, "frames") > number(&first, "frames"), "{first:?} then {second:?}");
    let later = screenshot(&sb, port, "later.png");
    assert!(shot != later, "two screenshots 1.5 s apart are the same picture");
    let kept = gyreswarm_tests::bin_dir().join("view-live.png");
    std::fs::write(&kept, &later).unwrap_or_else(|e| panic!("cannot keep the screenshot {}: {e}", kept.display()));
    let done = run.wait_output(DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{}", stderr(&done));
    assert!(stderr(&done).contains(&format!("the run's view is at http://127.0.0.1:{port}/")), "{}", stderr(&done));
    assert!(!sb.path().join("live/record").exists(), "the view's own reading of the run is removed");
    // The finished run, played back from its CSVs.
    let port = free_port();
    let mut cmd = sb.harness();
    cmd.arg("view").arg(sb.path().join("live")).args(["--pace", "50"]).arg(format!("--view=127.0.0.1:{port}"));
    let view = sb.spawn(&mut cmd);
    wait_for_view(port);
    let played = status(&sb, port, 1000);
    assert_eq!(number(&played, "drawn"), 40, "{played:?}");
    assert!(get(port, "/meta").is_some_and(|m| m.contains("\"live\":false")));
    view.signal("INT");
    let done = view.wait_output(DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{}", stderr(&done));
    assert!(gyreswarm_tests::stdout(&done).contains("states from population.csv and snapshots.csv"), "{}", gyreswarm_tests::stdout(&done));
}

#[test]
fn the_live_view_follows_a_multi_process_run_and_its_faults_and_plays_a_recording_back() {
    let sb = Sandbox::new();
    let port = free_port();
    let ns = Namespace::new();
    let mut cmd = sb.harness();
    cmd.args([
        "run",
        "ring",
        "--robots",
        "12",
        "--set",
        "t_end=100000",
        "--fault",
        "kill:at=2:robots=3",
        "--quiet",
        "--no-plot",
        "--record",
    ])
    .args(["--out", "live", "--namespace", ns.id()])
    .arg(format!("--view=127.0.0.1:{port}"));
    let run = sb.spawn(&mut cmd);
    wait_for_view(port);
    let first = status(&sb, port, 800);
    assert_eq!(number(&first, "drawn"), 12, "{first:?}");
    let second = status(&sb, port, 800);
    assert!(number(&second, "tick") > number(&first, "tick"), "{first:?} then {second:?}");
    let lost =
        gyreswarm_tests::wait_until(Duration::from_secs(30), || get(port, "/updates?since=0").is_some_and(|b| b.contains("robot 3 lost")));
    assert!(lost, "the killed robot is in the view's notes");
    run.signal("INT");
    let done = run.wait_output(DEADLINE);
    assert_eq!(code(&done.status), Some(130), "{}", stderr(&done));
    assert!(ns.files().is_empty(), "the run left shared memory: {:?}", ns.files());
    // Played back from its recording.
    let port = free_port();
    let mut cmd = sb.harness();
    cmd.arg("view").arg(sb.path().join("live")).arg(format!("--view=127.0.0.1:{port}"));
    let view = sb.spawn(&mut cmd);
    wait_for_view(port);
    let played = status(&sb, port, 800);
    assert_eq!(number(&played, "drawn"), 12, "{played:?}");
    view.signal("INT");
    let done = view.wait_output(DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{}", stderr(&done));
    assert!(gyreswarm_tests::stdout(&done).contains("states from run.mcap"), "{}", gyreswarm_tests::stdout(&done));
}
