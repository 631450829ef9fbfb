//! Recording (`harness run --record`): `run.mcap` read back with the `mcap` Python package,
//! a reader independent of the Rust crate that writes it (`tests/data/read_mcap.py`). Its
//! channels and schemas, a message per robot and tick, the same recording in both modes (but
//! for the wall-clock fields), what the message faults did to each message, and the
//! commands of robots that keep no record of their own.

use std::path::Path;
use std::time::Duration;

use gyreswarm_tests::{MESSAGE_FAULTS as FAULTS, Namespace, Sandbox, code, stderr};
use serde_json::Value;

const DEADLINE: Duration = Duration::from_secs(300);

/// `read_mcap.py`'s account of `dir/run.mcap`.
fn read(sb: &Sandbox, dir: &str) -> Value {
    let python = gyreswarm_tests::python_agent();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/read_mcap.py");
    let mut cmd = std::process::Command::new(&python);
    cmd.arg(&script).arg(sb.path().join(dir).join("run.mcap"));
    let done = sb.run(&mut cmd, DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{}", stderr(&done));
    serde_json::from_slice(&done.stdout).expect("read_mcap.py prints JSON")
}

/// Run the harness with `args`, which must succeed and leave no shared memory.
fn run(sb: &Sandbox, args: &[&str], multi_process: bool) {
    let ns = Namespace::new();
    let mut cmd = sb.harness();
    cmd.args(args);
    if multi_process {
        cmd.args(["--namespace", ns.id()]);
    }
    let done = sb.run(&mut cmd, DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{}", stderr(&done));
    assert!(ns.files().is_empty(), "the run left shared memory: {:?}", ns.files());
}

fn count(v: &Value, topic: &str) -> u64 {
    v["counts"][topic].as_u64().unwrap_or(0)
}

#[test]
fn a_recording_has_every_message_once_and_is_the_same_in_both_modes() {
    let sb = Sandbox::new();
    let common = ["run", "ring", "--robots", "20", "--seed", "3", "--set", "t_end=20", "--quiet", "--no-plot"];
    run(&sb, &[&common[..], &["--record", "--out", "mp"]].concat(), true);
    run(&sb, &[&common[..], &["--record", "--in-process", "--out", "ip"]].concat(), false);
    run(&sb, &[&common[..], &["--in-process", "--out", "plain"]].concat(), false);
    // Recording changes no result.
    assert!(gyreswarm_tests::result_files(&sb.path().join("ip")) == gyreswarm_tests::result_files(&sb.path().join("plain")));
    assert!(gyreswarm_tests::result_files(&sb.path().join("mp")) == gyreswarm_tests::result_files(&sb.path().join("plain")));
    for dir in ["mp", "ip"] {
        assert!(!sb.path().join(dir).join("record").exists(), "{dir}: the raw recording is removed once in run.mcap");
    }
    let (mp, ip) = (read(&sb, "mp"), read(&sb, "ip"));
    for v in [&mp, &ip] {
        let channels = v["channels"].as_object().expect("channels");
        let want = [
            ("/robots/samples", "gyreswarm.Sample"),
            ("/robots/commands", "gyreswarm.Command"),
            ("/robots/bids", "gyreswarm.Bid"),
            ("/robots/bid_sets", "gyreswarm.BidSet"),
            ("/world/state", "gyreswarm.WorldState"),
            ("/scene/swarm", "foxglove.SceneUpdate"),
            ("/scene/cells", "foxglove.SceneUpdate"),
            ("/faults", "foxglove.Log"),
        ];
        assert_eq!(channels.len(), want.len(), "{v}");
        for (topic, schema) in want {
            let c = &channels[topic];
            assert_eq!(c["schema"], schema, "{topic}");
            assert_eq!((c["schema_encoding"].as_str(), c["encoding"].as_str()), (Some("jsonschema"), Some("json")), "{topic}");
        }
        assert_eq!(v["schemas_ok"], true);
        assert_eq!(v["log_time_sorted"], true);
        // 20 robots, 200 ticks: a sample and a command per robot and tick, once each.
        assert_eq!(count(v, "/robots/samples"), 20 * 200, "{}", v["counts"]);
        assert_eq!(count(v, "/robots/commands"), 20 * 200, "{}", v["counts"]);
        assert!(v["unique"].as_object().expect("unique").values().all(|u| u == true), "{}", v["unique"]);
        assert_eq!(v["delivered"]["in-time"].as_u64(), Some(20 * 200));
        // Every bid made is answered by its cell's set at the next tick (no faults).
        assert!(count(v, "/robots/bids") > 0 && count(v, "/robots/bids") == count(v, "/robots/bid_sets"), "{}", v["counts"]);
        assert_eq!(v["fates"]["/robots/bids"]["sent"].as_u64(), Some(count(v, "/robots/bids")));
        // The world every record period (a row of population.csv each), the cells once.
        let rows = sb.read("ip/population.csv").lines().count() as u64 - 1;
        assert_eq!(count(v, "/world/state"), rows);
        assert_eq!(count(v, "/scene/swarm"), rows);
        assert_eq!(count(v, "/scene/cells"), 1);
        // The file's own statistics agree with what was read.
        assert_eq!(v["statistics"], v["counts"]);
    }
    assert_eq!(mp["digests"], ip["digests"], "the two modes record the same messages");

    // Replayed by this build, every robot does as it did; with another setting, not.
    let (done, out) = replay(&sb, &["mp", "--check"]);
    assert_eq!(code(&done.status), Some(0), "{out}{}", stderr(&done));
    assert!(out.contains("0 of 20 robots differ (4000 robot-ticks replayed)"), "{out}");
    let (done, out) = replay(&sb, &["ip", "--robot", "4"]);
    assert_eq!(code(&done.status), Some(0), "{out}{}", stderr(&done));
    assert!(out.contains("robot 4: 200 ticks replayed, every command and bid as recorded"), "{out}");
    let (done, out) = replay(&sb, &["ip", "--robot", "4", "--set", "controller.d_min=0.5"]);
    assert_eq!(code(&done.status), Some(3), "a difference has exit code 3: {out}{}", stderr(&done));
    assert!(out.contains("robot 4 differs first at tick") && out.contains("recorded: ") && out.contains("replayed: "), "{out}");
    let (done, out) = replay(&sb, &["ip", "--check", "--set", "controller.d_min=0.5"]);
    assert_eq!(code(&done.status), Some(3), "{out}{}", stderr(&done));
    assert!(out.contains("of 20 robots differ") && !out.contains(" 0 of 20"), "{out}");
}

/// `harness replay ARGS` (the run directory first, relative to the sandbox): its output and
/// stdout.
fn replay(sb: &Sandbox, args: &[&str]) -> (std::process::Output, String) {
    let mut cmd = sb.harness();
    cmd.arg("replay").arg(sb.path().join(args[0])).args(&args[1..]);
    let done = sb.run(&mut cmd, DEADLINE);
    let out = gyreswarm_tests::stdout(&done);
    (done, out)
}

#[test]
fn a_recording_says_what_the_message_faults_did_to_each_message_in_both_modes() {
    let sb = Sandbox::new();
    let mut common = vec!["run", "ring", "--robots", "40", "--seed", "5", "--set", "t_end=30", "--quiet", "--no-plot", "--record"];
    common.extend(FAULTS.iter().flat_map(|f| ["--fault", f]));
    run(&sb, &[&common[..], &["--out", "mp"]].concat(), true);
    run(&sb, &[&common[..], &["--in-process", "--out", "ip"]].concat(), false);
    let (mp, ip) = (read(&sb, "mp"), read(&sb, "ip"));
    assert_eq!(mp["digests"], ip["digests"], "the two modes record the same messages, faults and all");
    let bids = &mp["fates"]["/robots/bids"];
    for fate in ["sent", "dropped", "delayed", "duplicated", "reordered", "again", "late", "partitioned"] {
        assert!(bids[fate].as_u64().is_some_and(|n| n > 0), "no bid {fate}: {bids}");
    }
    let commands = &mp["fates"]["/robots/commands"];
    for fate in ["sent", "dropped", "delayed"] {
        assert!(commands[fate].as_u64().is_some_and(|n| n > 0), "no command {fate}: {commands}");
    }
    // A command a fault dropped reaches the world unusable: a miss.
    assert_eq!(mp["dropped_commands_missed"], true);
    assert_eq!(mp["delivered"]["missed"], commands["dropped"], "{}", mp["delivered"]);
    // Each fault is a log line at its tick.
    assert_eq!(mp["faults"].as_array().map(Vec::len), Some(FAULTS.len()), "{}", mp["faults"]);
    // Replayed with the same faults, every robot does as it did, faults and all.
    for dir in ["mp", "ip"] {
        let (done, out) = replay(&sb, &[dir, "--check"]);
        assert_eq!(code(&done.status), Some(0), "{dir}: {out}{}", stderr(&done));
        assert!(out.contains("0 of 40 robots differ"), "{dir}: {out}");
    }
    // And as processes over iceoryx2, the built-in agent and the Python one: robot 0 had a
    // bid dropped and commands delayed and dropped, 2 a bid reordered, 3 one duplicated and
    // one cut off, 21 a bid delayed and no set at one auction.
    let agent = gyreswarm_tests::bin("agent").display().to_string();
    let python = format!("{} -m gyreswarm_agent", gyreswarm_tests::python_agent().display());
    for (robot, program) in [("0", &agent), ("2", &agent), ("3", &agent), ("21", &agent), ("2", &python), ("21", &python)] {
        let (done, out) = replay(&sb, &["mp", "--robot", robot, "--agent", program]);
        assert_eq!(code(&done.status), Some(0), "robot {robot} in {program}: {out}{}", stderr(&done));
        assert!(out.contains(&format!("robot {robot}: 300 ticks replayed, every command and bid as recorded")), "{out}");
    }
    let (done, out) = replay(&sb, &["mp", "--robot", "0", "--agent", &agent, "--set", "controller.d_min=0.5"]);
    assert_eq!(code(&done.status), Some(3), "{out}{}", stderr(&done));
    assert!(out.contains("robot 0 differs first at tick"), "{out}");
}

#[test]
fn robots_that_keep_no_record_have_their_commands_from_the_world_and_a_lost_robot_is_logged() {
    let python = gyreswarm_tests::python_agent();
    let sb = Sandbox::new();
    let table = format!("agent=[{{ program = '{}', args = ['-m', 'gyreswarm_agent'], ids = ['0..5'] }}]", python.display());
    let args = [
        "run",
        "ring",
        "--robots",
        "10",
        "--seed",
        "2",
        "--set",
        "t_end=10",
        "--quiet",
        "--no-plot",
        "--record",
        "--set",
        &table,
        "--fault",
        "kill:at=5:robots=7",
        "--fault",
        "restart:at=3:for=0.2:robots=8",
        "--out",
        "mixed",
    ];
    run(&sb, &args, true);
    let v = read(&sb, "mixed");
    // Robots 5..10 record their own samples (robot 7, killed at tick 50 before it wrote its
    // record, none; robot 8 but for its restart), robots 0..5 none.
    let samples = count(&v, "/robots/samples");
    assert!((3 * 100..5 * 100 - 50).contains(&samples), "{}", v["counts"]);
    // Every command the world took is there, once: from the robots' own records or the
    // world's (all of the Python robots', and robot 7's 50).
    assert_eq!(v["unique"]["/robots/commands"], true);
    assert!(count(&v, "/robots/commands") >= 5 * 100 + 3 * 100 + 50, "{}", v["counts"]);
    let faults: Vec<&str> = v["faults"].as_array().expect("faults").iter().filter_map(Value::as_str).collect();
    assert!(faults.iter().any(|f| f.contains("(kill) at t = 5, carried out, robots [7]")), "{faults:?}");
    assert!(faults.iter().any(|f| f.starts_with("robot 7 lost")), "{faults:?}");
    // The robots with a record replay as they ran (how much of robot 8's comes after its
    // restart depends on the machine's speed); the others have nothing to replay, and
    // replaying one of them says so.
    let (done, out) = replay(&sb, &["mixed", "--check"]);
    assert_eq!(code(&done.status), Some(0), "{out}{}", stderr(&done));
    assert!(out.contains("0 of ") && out.contains("robots keep no record of their own"), "{out}");
    // In one process a restart is at once: the restarted robot replays with a new
    // controller from the fault's tick on, as it ran.
    let args = [
        "run",
        "ring",
        "--robots",
        "10",
        "--seed",
        "2",
        "--set",
        "t_end=20",
        "--quiet",
        "--no-plot",
        "--record",
        "--in-process",
        "--fault",
        "restart:at=3:for=0.2:robots=8",
        "--fault",
        "kill:at=5:robots=7",
        "--out",
        "restarted",
    ];
    run(&sb, &args, false);
    let (done, out) = replay(&sb, &["restarted", "--check"]);
    assert_eq!(code(&done.status), Some(0), "{out}{}", stderr(&done));
    assert!(out.contains("0 of 10 robots differ (1850 robot-ticks replayed)"), "{out}");
    let (done, _) = replay(&sb, &["mixed", "--robot", "1"]);
    assert_eq!(code(&done.status), Some(1));
    assert!(stderr(&done).contains("robot 1 of") && stderr(&done).contains("keeps no record of its own"), "{}", stderr(&done));
}

#[test]
fn inspect_lists_a_live_runs_services_and_nodes_as_iceoryx2_sees_them() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let mut cmd = sb.harness();
    cmd.args(["run", "ring", "--robots", "6", "--set", "t_end=100000", "--quiet", "--no-plot", "--out", "live", "--namespace", ns.id()]);
    let live = sb.spawn(&mut cmd);
    let inspect = |args: &[&str]| {
        let mut cmd = sb.harness();
        cmd.arg("inspect").args(args);
        sb.run(&mut cmd, DEADLINE)
    };
    // Every robot connected: its node is there.
    let ready = gyreswarm_tests::wait_until(Duration::from_secs(60), || {
        let done = inspect(&[ns.id(), "--json"]);
        serde_json::from_slice::<Value>(&done.stdout).is_ok_and(|v| v["nodes"].as_array().is_some_and(|n| n.len() == 6 + 2))
    });
    assert!(ready, "the run's nodes never all showed");
    let listed = inspect(&[]);
    assert!(gyreswarm_tests::stdout(&listed).contains(&format!("{}: live", ns.id())), "{}", gyreswarm_tests::stdout(&listed));
    let by_dir = inspect(&[sb.path().join("live").to_str().expect("path"), "--json"]);
    assert_eq!(code(&by_dir.status), Some(0), "{}", stderr(&by_dir));
    let v: Value = serde_json::from_slice(&by_dir.stdout).expect("JSON");
    let nodes = v["nodes"].as_array().expect("nodes");
    let names: Vec<&str> = nodes.iter().filter_map(|n| n["name"].as_str()).collect();
    for name in ["world", "robot-0", "robot-5"] {
        assert!(names.contains(&name), "{names:?}");
    }
    assert!(nodes.iter().all(|n| n["life"] == "alive" && n["pid"].as_i64().is_some_and(|p| p > 0)), "{nodes:?}");
    let services = v["services"].as_array().expect("services");
    let named = |name: &str| services.iter().find(|s| s["name"] == name).unwrap_or_else(|| panic!("no service {name}: {services:?}"));
    assert_eq!(named("gyreswarm/robot/3/down")["pattern"], "blackboard");
    assert_eq!(named("gyreswarm/cell/0/bids")["pattern"], "publish-subscribe");
    let text = gyreswarm_tests::stdout(&inspect(&[ns.id()]));
    assert!(text.contains(&format!("namespace {}: {} services, 8 nodes (8 alive)", ns.id(), services.len())), "{text}");
    live.signal("INT");
    let done = live.wait_output(DEADLINE);
    assert_eq!(code(&done.status), Some(130), "{}", stderr(&done));
    assert!(ns.files().is_empty(), "the run left shared memory: {:?}", ns.files());
    let gone = inspect(&[ns.id()]);
    assert_eq!(code(&gone.status), Some(1));
    assert!(stderr(&gone).contains("the run is over"), "{}", stderr(&gone));
}
