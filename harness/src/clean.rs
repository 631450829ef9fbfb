//! `harness clean`: remove what earlier multi-process runs left in /dev/shm (a harness that
//! was SIGKILLed cannot clean up after itself), never touching a live run.
//!
//! A run's namespace is its root directory `<shm>/<id>/` and the files `<id>_*`. The root
//! holds `owner` (the harness's pid and its start time, which tells a live harness from a
//! reused pid) and `pids` (the world's and the robots'). A namespace is live while its owner
//! runs or any process it lists runs; only dead ones are removed. Files `<id>_*` whose root is
//! gone belong to a dead run when `<id>` is a harness-made id (`gs<pid>x<n>`) whose pid is no
//! running harness; others are left, since nothing says whose they are.

use std::path::{Path, PathBuf};

use cellbus::ipc::{RunNamespace, process_running};

/// The start time of process `pid` (clock ticks since boot, field 22 of `/proc/<pid>/stat`).
fn start_time(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let (_, rest) = stat.rsplit_once(')')?;
    // Fields after the command name start at field 3 (the state).
    rest.split_whitespace().nth(22 - 3).and_then(|v| v.parse().ok())
}

/// Record this process as the owner of the namespace rooted at `root`.
pub fn write_owner(root: &Path) -> std::io::Result<()> {
    let pid = std::process::id();
    std::fs::write(root.join("owner"), format!("{pid} {}\n", start_time(pid).unwrap_or(0)))
}

/// Whether the owner recorded in `root/owner` is the process still running.
fn owner_alive(root: &Path) -> Option<bool> {
    let text = std::fs::read_to_string(root.join("owner")).ok()?;
    let mut fields = text.split_whitespace().map(|v| v.parse::<u64>().ok());
    let (pid, started) = (fields.next()??, fields.next()??);
    let pid = u32::try_from(pid).ok()?;
    Some(process_running(pid) && start_time(pid) == Some(started))
}

/// Whether any process listed in `root/pids` runs.
fn listed_alive(root: &Path) -> bool {
    std::fs::read_to_string(root.join("pids"))
        .map(|t| t.lines().filter_map(|l| l.trim().parse::<u32>().ok()).any(process_running))
        .unwrap_or(false)
}

/// The harness pid in a harness-made namespace id `gs<pid>x<n>`.
fn harness_pid(id: &str) -> Option<u32> {
    let rest = id.strip_prefix("gs")?;
    let (pid, n) = rest.split_once('x')?;
    (n.chars().all(|c| c.is_ascii_digit()) && !n.is_empty()).then_some(())?;
    pid.parse().ok()
}

/// What `clean` found for one namespace.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    pub id: String,
    pub files: usize,
    /// Why it is live (kept), or None (removed, or to remove in a dry run).
    pub live: Option<String>,
}

/// Every namespace in `shm`, judged live or dead; dead ones are removed unless `dry_run`.
pub fn clean(shm: &Path, dry_run: bool) -> std::io::Result<Vec<Found>> {
    let mut ids: Vec<String> = Vec::new();
    let mut loose: Vec<String> = Vec::new();
    for entry in std::fs::read_dir(shm)? {
        let Ok(entry) = entry else { continue };
        let name = entry.file_name().to_string_lossy().into_owned();
        let path = entry.path();
        if path.is_dir() && (path.join("owner").exists() || path.join("pids").exists()) {
            ids.push(name);
        } else if let Some((id, _)) = name.split_once('_')
            && harness_pid(id).is_some()
        {
            loose.push(id.to_string());
        }
    }
    loose.sort();
    loose.dedup();
    loose.retain(|id| !ids.contains(id));
    ids.sort();
    let mut found = Vec::new();
    for id in ids.iter().chain(&loose) {
        let ns = RunNamespace { id: id.clone(), shm: shm.to_path_buf(), robots: 0, cells: 0 };
        let root: PathBuf = ns.root();
        let live = if root.exists() {
            match owner_alive(&root) {
                Some(true) => Some("its harness is running".to_string()),
                _ if listed_alive(&root) => Some("some of its processes are running".to_string()),
                _ => None,
            }
        } else {
            // Loose files of a harness-made id: the id names the harness.
            harness_pid(id).filter(|&pid| process_running(pid)).map(|pid| format!("process {pid}, which made it, is running"))
        };
        let files = ns.files().len();
        if live.is_none() && !dry_run {
            ns.remove()?;
        }
        found.push(Found { id: id.clone(), files, live });
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn harness_ids_name_their_pid() {
        assert_eq!(harness_pid("gs123x0"), Some(123));
        assert_eq!(harness_pid("gs123x"), None);
        assert_eq!(harness_pid("e2e123"), None);
        assert_eq!(harness_pid("gsx1"), None);
    }

    #[test]
    fn a_dead_namespace_is_removed_and_a_live_one_kept() {
        let shm = tempfile::tempdir().expect("tempdir");
        // Dead: an owner that cannot be running (pid 0 is never a process).
        std::fs::create_dir(shm.path().join("dead1")).expect("mkdir");
        std::fs::write(shm.path().join("dead1/owner"), "0 0\n").expect("write");
        std::fs::write(shm.path().join("dead1/pids"), "0\n").expect("write");
        // Live: owned by this test process.
        std::fs::create_dir(shm.path().join("live1")).expect("mkdir");
        write_owner(&shm.path().join("live1")).expect("owner");
        // Loose files of a harness-made id whose harness is gone.
        std::fs::write(shm.path().join("gs0x3_abc.data"), "x").expect("write");
        std::fs::write(shm.path().join("unrelated.data"), "x").expect("write");

        let dry = clean(shm.path(), true).expect("clean");
        assert_eq!(dry.iter().filter(|f| f.live.is_none()).count(), 2, "{dry:?}");
        assert!(shm.path().join("dead1").exists(), "a dry run removed something");

        let done = clean(shm.path(), false).expect("clean");
        let live: Vec<&str> = done.iter().filter(|f| f.live.is_some()).map(|f| f.id.as_str()).collect();
        assert_eq!(live, ["live1"]);
        assert!(!shm.path().join("dead1").exists());
        assert!(!shm.path().join("gs0x3_abc.data").exists());
        assert!(shm.path().join("live1/owner").exists());
        assert!(shm.path().join("unrelated.data").exists());
    }
}
