//! Starting the run's processes: each child gets its own process group (a terminal's Ctrl-C
//! reaches only the harness, which then ends the run in order), a parent-death signal (SIGTERM
//! when the harness dies, so nothing outlives it), and no inherited file descriptors beyond
//! stdin, stdout and stderr (iceoryx2 opens some files without close-on-exec; a robot started
//! with them held 97 fds instead of 27). The harness is also a child subreaper
//! (`become_subreaper`): robots forked by a launcher it started (`agent --fork`) become its
//! own children when that launcher exits, so it reaps them as it does the processes it
//! spawned itself.
//!
//! This is the one module with `unsafe`: `pre_exec` runs between fork and exec.

#![allow(unsafe_code)]

use std::os::unix::process::CommandExt;
use std::process::{Child, Command};

use rustix::process::{Pid, Signal};

/// Spawn `command` as described above.
pub fn spawn(command: &mut Command) -> std::io::Result<Child> {
    command.process_group(0);
    let parent = rustix::process::getpid();
    // SAFETY: the closure runs in the forked child before exec and only makes two system
    // calls, both async-signal-safe; it touches no memory shared with the parent.
    unsafe {
        command.pre_exec(move || {
            rustix::process::set_parent_process_death_signal(Some(Signal::TERM))?;
            // Had the harness died before that call, no signal would come: stop here.
            if rustix::process::getppid() != Some(parent) {
                return Err(std::io::Error::other("the harness died while starting this process"));
            }
            // Mark every fd above stderr close-on-exec rather than closing it, so std's own
            // exec-error pipe (already close-on-exec) keeps working.
            let rc = libc::syscall(libc::SYS_close_range, 3u32, u32::MAX, libc::CLOSE_RANGE_CLOEXEC);
            if rc != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    command.spawn()
}

/// Make this process the reaper of its descendants whose parent exits (`PR_SET_CHILD_SUBREAPER`):
/// they become its children rather than init's. Harmless to call again.
pub fn become_subreaper() -> std::io::Result<()> {
    rustix::process::set_child_subreaper(Some(rustix::process::getpid())).map_err(std::io::Error::from)
}

/// Send `signal` to process `pid` (one we started). Errors (it is already gone) are ignored.
pub fn signal(pid: u32, signal: Signal) {
    if let Some(pid) = Pid::from_raw(pid as i32) {
        let _ = rustix::process::kill_process(pid, signal);
    }
}
