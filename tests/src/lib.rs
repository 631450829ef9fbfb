//! The end-to-end fixture: find the real binaries, run them in a private temporary
//! directory with a watchdog deadline on every wait, and clean up on `Drop`, also when a test
//! fails. Processes are only ever signalled by the PIDs this fixture started.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

/// The directory holding the workspace's built binaries (`target/<profile>/`), found from the
/// test executable's own path (`target/<profile>/deps/e2e-<hash>`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test knows its own path");
    let deps = exe.parent().expect("test binaries live in target/<profile>/deps");
    deps.parent().expect("deps has a parent").to_path_buf()
}

/// The path of binary `name`, which must have been built (`cargo build --workspace --bins`).
pub fn bin(name: &str) -> PathBuf {
    let path = bin_dir().join(name);
    assert!(
        path.exists(),
        "{} is missing: build the binaries first with `cargo build --workspace --bins` (the README's test command does)",
        path.display()
    );
    path
}

/// One test's private working directory, removed on drop.
#[derive(Debug)]
pub struct Sandbox {
    dir: tempfile::TempDir,
}

impl Default for Sandbox {
    fn default() -> Sandbox {
        Sandbox::new()
    }
}

impl Sandbox {
    pub fn new() -> Sandbox {
        Sandbox { dir: tempfile::Builder::new().prefix("gyreswarm-e2e-").tempdir().expect("temporary directory") }
    }

    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// A `harness` command running in this sandbox.
    pub fn harness(&self) -> Command {
        let mut cmd = Command::new(bin("harness"));
        cmd.current_dir(self.path()).env("GYRESWARM_LOG", "warn").stdin(Stdio::null());
        cmd
    }

    /// Run `cmd` to completion within `deadline`, capturing its output.
    pub fn run(&self, cmd: &mut Command, deadline: Duration) -> Output {
        self.spawn(cmd).wait_output(deadline)
    }

    /// Start `cmd` in the background; it is killed on drop unless waited for.
    pub fn spawn(&self, cmd: &mut Command) -> Spawned {
        let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("spawn");
        // Drained from the start, so a chatty child never blocks on a full pipe.
        let drain = |pipe: Option<Box<dyn Read + Send>>| {
            std::thread::spawn(move || {
                let mut bytes = Vec::new();
                if let Some(mut pipe) = pipe {
                    let _ = pipe.read_to_end(&mut bytes);
                }
                bytes
            })
        };
        let stdout = drain(child.stdout.take().map(|p| Box::new(p) as Box<dyn Read + Send>));
        let stderr = drain(child.stderr.take().map(|p| Box::new(p) as Box<dyn Read + Send>));
        Spawned { child: Some(child), stdout: Some(stdout), stderr: Some(stderr) }
    }

    /// Read a file of the sandbox as text.
    pub fn read(&self, rel: impl AsRef<Path>) -> String {
        let path = self.path().join(rel);
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
    }

    /// Read a JSON file of the sandbox.
    pub fn json(&self, rel: impl AsRef<Path>) -> serde_json::Value {
        serde_json::from_str(&self.read(rel)).expect("valid JSON")
    }
}

/// A child process this test started; SIGKILLed and reaped on drop if still running.
#[derive(Debug)]
pub struct Spawned {
    child: Option<Child>,
    stdout: Option<std::thread::JoinHandle<Vec<u8>>>,
    stderr: Option<std::thread::JoinHandle<Vec<u8>>>,
}

impl Spawned {
    pub fn pid(&self) -> u32 {
        self.child.as_ref().expect("running").id()
    }

    /// Send `signal` (a name such as `INT`) to this child, by its PID.
    pub fn signal(&self, signal: &str) {
        let status = Command::new("kill").arg(format!("-{signal}")).arg(self.pid().to_string()).status().expect("kill(1)");
        assert!(status.success(), "kill -{signal} {} failed", self.pid());
    }

    /// Wait for the child to end within `deadline`; panics (after killing it) otherwise.
    pub fn wait_output(mut self, deadline: Duration) -> Output {
        let mut child = self.child.take().expect("running");
        let start = Instant::now();
        let status = loop {
            match child.try_wait().expect("try_wait") {
                Some(status) => break status,
                None if start.elapsed() > deadline => {
                    let _ = child.kill();
                    let _ = child.wait();
                    let stderr = self.stderr.take().map(|t| t.join().unwrap_or_default()).unwrap_or_default();
                    panic!("watchdog: process did not end within {deadline:?}; stderr:\n{}", String::from_utf8_lossy(&stderr));
                }
                None => std::thread::sleep(Duration::from_millis(10)),
            }
        };
        let join = |t: Option<std::thread::JoinHandle<Vec<u8>>>| t.map(|t| t.join().unwrap_or_default()).unwrap_or_default();
        Output { status, stdout: join(self.stdout.take()), stderr: join(self.stderr.take()) }
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Poll `cond` every 10 ms until it holds or `deadline` passes; returns whether it held.
pub fn wait_until(deadline: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < deadline {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    cond()
}

/// The process's exit code, for assertions.
pub fn code(status: &ExitStatus) -> Option<i32> {
    status.code()
}

/// stderr as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// stdout as text.
pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A multi-process run's iceoryx2 namespace, named by the test (`harness run --namespace`).
/// On drop it ends whatever of the run is still alive, by the PIDs the harness recorded in the
/// namespace (and only processes whose command line names the namespace, so a PID reused
/// since is left alone), and removes the namespace's files: a failing test leaves nothing.
#[derive(Debug)]
pub struct Namespace {
    id: String,
}

impl Default for Namespace {
    fn default() -> Namespace {
        Namespace::new()
    }
}

impl Namespace {
    pub fn new() -> Namespace {
        static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Namespace { id: format!("e2e{}n{k}", std::process::id()) }
    }

    pub fn id(&self) -> &str {
        &self.id
    }

    /// Every file of the run left in `/dev/shm`.
    pub fn files(&self) -> Vec<PathBuf> {
        let prefix = format!("{}_", self.id);
        let mut out: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
            .map(|d| d.flatten().filter(|e| e.file_name().to_string_lossy().starts_with(&prefix)).map(|e| e.path()).collect())
            .unwrap_or_default();
        let root = Path::new("/dev/shm").join(&self.id);
        if root.exists() {
            out.push(root);
        }
        out
    }

    /// Which of `pids` are still running processes of this run (a zombie, whose command line
    /// is empty, is not).
    pub fn alive(&self, pids: &[u32]) -> Vec<u32> {
        pids.iter()
            .copied()
            .filter(|pid| std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| String::from_utf8_lossy(&c).contains(&self.id)))
            .collect()
    }

    /// The PIDs the harness recorded for the run so far.
    pub fn recorded_pids(&self) -> Vec<u32> {
        std::fs::read_to_string(Path::new("/dev/shm").join(&self.id).join("pids"))
            .map(|t| t.lines().filter_map(|l| l.trim().parse().ok()).collect())
            .unwrap_or_default()
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        let pids = self.alive(&self.recorded_pids());
        for pid in &pids {
            let _ = Command::new("kill").arg("-KILL").arg(pid.to_string()).status();
        }
        wait_until(Duration::from_secs(5), || self.alive(&pids).is_empty());
        for path in self.files() {
            let _ = if path.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) };
        }
    }
}

/// Whether process `pid` has ended: gone, or a zombie. (Stricter than `Namespace::alive`,
/// which counts a process as gone once its command line is, early in its exit.)
pub fn ended(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |stat| {
        stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().next()).is_some_and(|s| s == "Z" || s == "X")
    })
}

/// The PIDs listed in a run's `processes.json`.
pub fn pids_of(processes: &serde_json::Value) -> Vec<u32> {
    processes["processes"].as_array().map(|a| a.iter().filter_map(|p| p["pid"].as_u64()).map(|p| p as u32).collect()).unwrap_or_default()
}

/// A run's files that two modes (or two layouts of one run) must agree on, as (name, text):
/// `population.csv`, `snapshots.csv`, `positions_final.csv`, and `summary.json` with its
/// wall-clock figure blanked.
pub fn result_files(dir: &Path) -> Vec<(String, String)> {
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

/// `result_files`, with `summary.json`'s account of which program each robot ran (`agents`)
/// left out: for runs that must agree although their robots ran other programs (a user's
/// program and the in-process harness of its crate, the built-in agent forked or started as
/// `--agent`).
pub fn result_files_any_program(dir: &Path) -> Vec<(String, String)> {
    result_files(dir)
        .into_iter()
        .map(|(f, text)| {
            if f != "summary.json" {
                return (f, text);
            }
            let mut v: serde_json::Value = serde_json::from_str(&text).expect("summary.json");
            v["agents"] = serde_json::Value::Null;
            (f, serde_json::to_string_pretty(&v).expect("json"))
        })
        .collect()
}

/// The Python agent (`agent/gyreswarm-agent`) installed in a virtual environment of the
/// tests' own (`target/<profile>/python-agent/venv`), made at the first call of a test
/// process and brought up to date with this checkout's sources at the first call of each,
/// with the `mcap` package (an MCAP reader independent of the Rust crate that writes them);
/// the environment's `python`. Needs `python3` (3.9 or newer, with `venv`) and PyPI, where
/// `iceoryx2` 0.10.0 comes from; without them it fails saying so (never skips).
pub fn python_agent() -> PathBuf {
    static MADE: std::sync::OnceLock<Result<PathBuf, String>> = std::sync::OnceLock::new();
    MADE.get_or_init(make_python_agent).clone().unwrap_or_else(|e| panic!("{e}"))
}

fn make_python_agent() -> Result<PathBuf, String> {
    let dir = bin_dir().join("python-agent");
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot make `{}`: {e}", dir.display()))?;
    // Test processes of several builds may share the directory: one at a time.
    let lock = std::fs::File::create(dir.join("lock")).map_err(|e| format!("cannot make the lock in `{}`: {e}", dir.display()))?;
    lock.lock().map_err(|e| format!("cannot lock `{}`: {e}", dir.display()))?;
    let venv = dir.join("venv");
    let python = venv.join("bin/python");
    let run = |what: &str, cmd: &mut Command| -> Result<(), String> {
        let out = cmd.output().map_err(|e| format!("{what}: cannot run `{:?}`: {e}", cmd.get_program()))?;
        if out.status.success() {
            return Ok(());
        }
        Err(format!("{what} failed ({}): {}{}", out.status, String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
    };
    if !python.exists() {
        run(
            "making the Python agent's virtual environment (the tests of robots in Python need python3 3.9 or newer with its venv module: Debian's python3 and python3-venv)",
            Command::new("python3").args(["-m", "venv"]).arg(&venv),
        )?;
    }
    let package = Path::new(env!("CARGO_MANIFEST_DIR")).join("../agent/gyreswarm-agent");
    let pip = |args: &[&str]| {
        let mut c = Command::new(&python);
        c.args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check"]).args(args);
        c
    };
    run("installing iceoryx2 0.10.0 from PyPI into the Python agent's environment", &mut pip(&["iceoryx2==0.10.0"]))?;
    run("installing the Python agent (agent/gyreswarm-agent) from this checkout", pip(&["--no-deps", "--force-reinstall"]).arg(&package))?;
    run("installing mcap 1.6.0 from PyPI (the tests' own reader of `run.mcap`)", &mut pip(&["mcap==1.6.0"]))?;
    Ok(python)
}

/// Headless Chromium (Debian's package `chromium`), installed with apt-get at the first call
/// when missing and this runs as root (as CI does); its path. Without it and without the
/// rights to install it, fails saying so (never skips).
pub fn chromium() -> PathBuf {
    static FOUND: std::sync::OnceLock<Result<PathBuf, String>> = std::sync::OnceLock::new();
    FOUND.get_or_init(find_chromium).clone().unwrap_or_else(|e| panic!("{e}"))
}

fn find_chromium() -> Result<PathBuf, String> {
    let path = PathBuf::from("/usr/bin/chromium");
    if path.exists() {
        return Ok(path);
    }
    // Test processes may ask at once: one installs.
    let lock_path = std::env::temp_dir().join("gyreswarm-chromium.lock");
    let lock = std::fs::File::create(&lock_path).map_err(|e| format!("cannot make `{}`: {e}", lock_path.display()))?;
    lock.lock().map_err(|e| format!("cannot lock `{}`: {e}", lock_path.display()))?;
    if path.exists() {
        return Ok(path);
    }
    let root = Command::new("id").arg("-u").output().is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    if !root || !Path::new("/usr/bin/apt-get").exists() {
        return Err(
            "the live view's tests need headless Chromium: install Debian's package `chromium` (as root: apt-get install chromium)".into(),
        );
    }
    for args in [&["update", "-qq"][..], &["install", "-y", "-qq", "chromium"][..]] {
        let out = Command::new("apt-get")
            .args(args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .output()
            .map_err(|e| format!("cannot run apt-get: {e}"))?;
        if !out.status.success() {
            return Err(format!("apt-get {} failed: {}", args.join(" "), String::from_utf8_lossy(&out.stderr)));
        }
    }
    if path.exists() { Ok(path) } else { Err("apt-get installed chromium, but /usr/bin/chromium is not there".into()) }
}

/// Message faults of every kind the robots play, early in the run.
pub const MESSAGE_FAULTS: &[&str] = &[
    "drop-bids:at=5:until=25:fraction=0.3:p=0.5",
    "delay-bids:at=5:until=30:fraction=0.2:ticks=2",
    "duplicate-bids:at=10:until=30:fraction=0.3",
    "reorder-bids:at=10:until=30:fraction=0.3",
    "drop-commands:at=3:until=30:fraction=0.2:p=0.3",
    "delay-commands:at=12:until=14:fraction=0.1:ms=5",
    "partition:at=15:until=25:cell=5",
];
