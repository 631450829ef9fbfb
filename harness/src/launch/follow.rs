//! Following the world: its stdout read on a thread and decoded (`world_process::control`),
//! the progress display its reports drive, the answers to the faults it announces, and the
//! stuck rule.
//!
//! The stuck rule: a connected world says something at least every
//! `control::HEARTBEAT_EVERY`, also from inside its waits for the robots, so one that says
//! nothing for `control::stuck_after(N)` is stuck (stopped, hung), whatever the deadlines.
//! Silence is counted only when no line is waiting (time the harness spends busy is not the
//! world's) and from after the harness answered a fault (carrying it out was the harness's
//! time). Connecting has its own, longer limit, set by the caller.
//!
//! It decides nothing about the run's files or how processes are ended: it returns what it
//! saw, and `mod.rs` acts on it.

use std::io::Write;
use std::process::ChildStdin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::bail;
use rustix::process::Signal;
use world_process::control::{Answer, Ended, Report};

use super::files::TickTimes;
use super::inject::inject;
use super::procs::{Swarm, describe, rss_kib};
use crate::spawn;

/// How long the world waits in silence for the answer to a fault before it goes on without
/// it (30 s, in the world binary), with room to spare: the silence allowed after a fault the
/// harness could not carry out.
const UNANSWERED_FAULT: Duration = Duration::from_secs(35);

/// How long a world told to stop (SIGTERM) may take to say `Done`.
const STOPPING: Duration = Duration::from_secs(30);

/// The world's `Done`: how the run ended, its missed robot-ticks and its tick times.
#[derive(Debug, Clone, Copy)]
pub(super) struct Done {
    pub ended: Ended,
    pub misses: u64,
    pub ticks: TickTimes,
}

impl Done {
    /// The `Done` in `report`, if it is one.
    fn of(report: &Report) -> Option<Done> {
        match *report {
            Report::Done { ended, misses, tick_p50_ms, tick_p99_ms, tick_max_ms } => {
                Some(Done { ended, misses, ticks: TickTimes { p50_ms: tick_p50_ms, p99_ms: tick_p99_ms, max_ms: tick_max_ms } })
            }
            _ => None,
        }
    }
}

/// What a wait for one report came to.
pub(super) enum Waited {
    Report,
    Stopped,
    Timeout,
}

/// A run followed to its end: the world's `Done`, and resident memory halfway through (the
/// world's, and the median and largest of the robots', in KiB).
pub(super) struct Followed {
    pub done: Done,
    pub world_rss_kib: Option<u64>,
    pub agent_rss_kib: Option<(u64, u64)>,
}

/// Why a connected run cannot go on.
pub(super) enum Broken {
    /// The world process ended without saying `Done`.
    WorldEnded(String),
    /// The world is alive but stuck: silent for too long, or not ending when told to.
    Stuck(String),
}

/// The world's stdout, read line by line on a thread and decoded, the progress display it
/// drives, and when the world last said anything (the stuck rule).
pub(super) struct Follow {
    lines: mpsc::Receiver<String>,
    pub progress: Progress,
    last_heard: Instant,
    /// How long the world may be silent now: `stuck_after`, or longer while it waits for an
    /// answer the harness did not give.
    silence: Duration,
    /// The stuck rule of this swarm (`control::stuck_after`).
    stuck_after: Duration,
}

impl Follow {
    pub fn new(lines: mpsc::Receiver<String>, progress: Progress, stuck_after: Duration) -> Follow {
        Follow { lines, progress, last_heard: Instant::now(), silence: stuck_after, stuck_after }
    }

    /// The next report within `wait`. A line that does not decode is warned about and
    /// skipped; it still shows the world is alive.
    fn next(&mut self, wait: Duration) -> Option<Report> {
        let until = Instant::now() + wait;
        loop {
            let line = self.lines.recv_timeout(until.saturating_duration_since(Instant::now())).ok()?;
            self.heard_now();
            match Report::decode(&line) {
                Ok(report) => {
                    if let Report::Tick { tick, t, rmse, .. } = report {
                        self.progress.update(tick, t, rmse);
                    }
                    return Some(report);
                }
                Err(e) => tracing::warn!("the world said something the harness does not understand; ignored: {e}"),
            }
        }
    }

    /// Count silence from now (after the harness itself was busy on the world's behalf).
    fn heard_now(&mut self) {
        self.last_heard = Instant::now();
        self.silence = self.stuck_after;
    }

    /// Allow `silence` from now until the world next speaks.
    fn expect_silence(&mut self, silence: Duration) {
        self.last_heard = Instant::now();
        self.silence = silence;
    }

    /// The silence allowed, if the world has now been silent longer.
    fn stuck(&self) -> Option<Duration> {
        (self.last_heard.elapsed() > self.silence).then_some(self.silence)
    }

    /// The world's `Done` if it comes within `grace` (other reports are consumed).
    fn wait_for_done(&mut self, grace: Duration) -> Option<Done> {
        let until = Instant::now() + grace;
        while Instant::now() < until {
            if let Some(done) = self.next(Duration::from_millis(50)).as_ref().and_then(Done::of) {
                return Some(done);
            }
        }
        None
    }

    /// Wait (while connecting) for a report matching `want`, watching the processes; an early
    /// end of any of them is an error naming it.
    pub fn until(
        &mut self,
        swarm: &mut Swarm,
        world_stdin: &mut Option<ChildStdin>,
        deadline: Instant,
        stop: &AtomicBool,
        want: impl Fn(&Report) -> bool,
    ) -> anyhow::Result<Waited> {
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(Waited::Stopped);
            }
            if Instant::now() >= deadline {
                return Ok(Waited::Timeout);
            }
            match self.next(Duration::from_millis(50)) {
                Some(report) if want(&report) => return Ok(Waited::Report),
                Some(_) => {}
                None => {
                    if let Some(failure) = swarm.first_ended() {
                        let msg = format!("the run could not start: {failure}");
                        swarm.ended = Some(msg.clone());
                        bail!(msg);
                    }
                    // A robot that ended before it said hello is a faulty robot, not a
                    // failed run: the world stops waiting for it.
                    for (robot, how) in swarm.ended_before_start() {
                        absent(swarm, world_stdin, robot, &how);
                    }
                }
            }
        }
    }

    /// Follow a connected run of `ticks` ticks until the world (process `world_pid`) says
    /// `Done`: carry out and answer (on `world_stdin`) the faults it announces, start
    /// restarted robots when due, pass a `stop` on to the world as SIGTERM, and watch the
    /// processes and the silence.
    pub fn until_done(
        &mut self,
        swarm: &mut Swarm,
        world_pid: u32,
        mut world_stdin: Option<ChildStdin>,
        stop: &AtomicBool,
        ticks: u64,
    ) -> Result<Followed, Broken> {
        let (mut world_rss_kib, mut agent_rss_kib) = (None, None);
        self.heard_now();
        let mut stop_sent_at: Option<Instant> = None;
        loop {
            swarm.start_due_restarts();
            if stop.load(Ordering::Relaxed) && stop_sent_at.is_none() {
                stop_sent_at = Some(Instant::now());
                spawn::signal(world_pid, Signal::TERM);
            }
            if stop_sent_at.is_some_and(|t| t.elapsed() > STOPPING) {
                return Err(Broken::Stuck(format!("the world process (pid {world_pid}) did not end within 30 s of SIGTERM")));
            }
            let heard = self.next(Duration::from_millis(100));
            if let Some(done) = heard.as_ref().and_then(Done::of) {
                return Ok(Followed { done, world_rss_kib, agent_rss_kib });
            }
            match heard {
                Some(Report::Fault { index, kind, tick, seconds, robots }) => match inject(swarm, index, &kind, tick, seconds, &robots) {
                    Ok(hit) => {
                        let answer = Answer::Go { index, hit: hit.iter().map(|&r| r as u32).collect() };
                        if let Some(stdin) = world_stdin.as_mut() {
                            // If the world is gone, its end is noticed below.
                            let _ = writeln!(stdin, "{}", answer.encode()).and_then(|()| stdin.flush());
                        }
                        // The time the harness took to carry it out is not the world's silence.
                        self.heard_now();
                    }
                    Err(e) => {
                        tracing::warn!(fault = index, kind, "cannot carry out the fault: {e:#}");
                        // Unanswered, the world waits for the answer in vain, silently, and
                        // then goes on with the fault not injected.
                        self.expect_silence(UNANSWERED_FAULT);
                    }
                },
                Some(Report::Tick { .. }) => {
                    if world_rss_kib.is_none() && self.progress.tick >= ticks / 2 {
                        world_rss_kib = swarm.world.as_ref().and_then(|w| rss_kib(w.pid()));
                        let mut agents: Vec<u64> = swarm.agents.iter().filter_map(|a| rss_kib(a.pid())).collect();
                        agents.sort_unstable();
                        agent_rss_kib = agents.last().map(|&max| (agents[agents.len() / 2], max));
                    }
                }
                Some(Report::Lost { robot, tick }) => {
                    tracing::debug!(robot, tick, "the world found the robot's process gone");
                    if let Some(p) = swarm.agent_mut(robot) {
                        let faulted = p.faulted;
                        if !faulted && p.poll() && !swarm.notes.contains_key(&robot) {
                            let how = describe(swarm.agent_mut(robot).and_then(|p| p.exit));
                            swarm.note(robot, &format!("was lost at tick {tick}: its process {how}"));
                        }
                    }
                }
                Some(Report::Refused { robot, why }) => {
                    end_robot(swarm, robot, 0);
                    if !swarm.notes.contains_key(&robot) {
                        swarm.note(robot, &format!("was not taken into the run: {why}"));
                    }
                }
                Some(Report::Hung { robot, misses }) if swarm.host_of(robot) != 0 => {
                    // An extra host's robot that goes silent is what a slow or cut link shows
                    // (and a host that is gone is found as such): it is not ended for it.
                    tracing::warn!(
                        robot,
                        misses,
                        host = swarm.host_of(robot),
                        "robot of an extra host silent for that many deadlines in a row; left running"
                    );
                }
                Some(Report::Hung { robot, misses }) => {
                    end_robot(swarm, robot, self.progress.tick);
                    swarm.note(robot, &format!("hung: it sent nothing the world could take (no command, in time or late) for {misses} command deadlines in a row, and was ended (SIGKILL)"));
                    self.heard_now();
                }
                Some(Report::Heartbeat | Report::Ready | Report::Connected { .. } | Report::Done { .. }) => {}
                None => {
                    log_robot_ends(swarm);
                    if let Some(failure) = swarm.world_ended() {
                        // The world may have ended just after writing `done`: that line may
                        // still be on its way through the pipe.
                        if let Some(done) = self.wait_for_done(Duration::from_secs(2)) {
                            return Ok(Followed { done, world_rss_kib, agent_rss_kib });
                        }
                        return Err(Broken::WorldEnded(failure));
                    }
                    if let Some(silent) = self.stuck() {
                        let secs = silent.as_secs_f64();
                        return Err(Broken::Stuck(format!(
                            "the world process (pid {world_pid}) has reported nothing for {secs} s: it is stuck"
                        )));
                    }
                }
            }
        }
    }
}

/// A robot process that ends is the world's to handle (its vehicle drifts on); the harness
/// only says so.
fn log_robot_ends(swarm: &mut Swarm) {
    for a in swarm.agents.iter_mut().filter(|a| a.exit.is_none()) {
        if a.poll() {
            let (robot, pid, how) = (a.robot.unwrap_or(0), a.pid(), describe(a.exit));
            if a.faulted {
                tracing::info!(robot, pid, "robot process ended by a fault: it {how}");
            } else if a.exited_cleanly() {
                // Told to stop by the world at the end (its `done` may still be on its way):
                // the usual end, not news.
                tracing::debug!(robot, pid, "robot process ended cleanly");
            } else {
                tracing::warn!(robot, pid, "robot process {how}; the run goes on without it");
            }
        }
    }
}

/// How the harness shows a run's progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgressMode {
    Bar,
    Lines,
    Quiet,
}

/// Progress: an indicatif bar on a terminal, a plain line every tenth of the run otherwise.
pub(super) struct Progress {
    mode: ProgressMode,
    ticks: u64,
    bar: Option<indicatif::ProgressBar>,
    started: Instant,
    next_line: u64,
    last_line: Instant,
    /// The last tick the world reported.
    tick: u64,
}

impl Progress {
    pub fn new(mode: ProgressMode, ticks: u64) -> Progress {
        Progress { mode, ticks, bar: None, started: Instant::now(), next_line: 0, last_line: Instant::now(), tick: 0 }
    }

    pub fn start(&mut self) {
        self.started = Instant::now();
        if self.mode == ProgressMode::Bar {
            let bar = indicatif::ProgressBar::new(self.ticks);
            let style = indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} ticks  {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
            bar.set_style(style.progress_chars("=> "));
            self.bar = Some(bar);
        }
    }

    fn update(&mut self, tick: u64, t: f64, rmse: f64) {
        self.tick = tick;
        let rate = tick as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
        match self.mode {
            ProgressMode::Bar => {
                if let Some(bar) = &self.bar {
                    bar.set_position(tick);
                    bar.set_message(format!("t = {t:.1}  {rate:.0} ticks/s  RMSE {rmse:.2}"));
                }
            }
            ProgressMode::Lines => {
                // Every tenth of the run, and at least every 10 s.
                if tick >= self.next_line || self.last_line.elapsed() >= Duration::from_secs(10) {
                    eprintln!("harness: t = {t:.1} ({tick}/{} ticks), {rate:.0} ticks/s, RMSE {rmse:.2}", self.ticks);
                    self.next_line = tick + (self.ticks / 10).max(1);
                    self.last_line = Instant::now();
                }
            }
            ProgressMode::Quiet => {}
        }
    }

    pub fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}

/// Tell the world (on its stdin) that robot `robot` will not connect, `why`, and note it.
pub(super) fn absent(swarm: &mut Swarm, world_stdin: &mut Option<ChildStdin>, robot: u32, why: &str) {
    if !swarm.absent.insert(robot) {
        return;
    }
    let note = swarm.note(robot, why);
    let answer = world_process::control::Answer::Absent { robot, why: note };
    if let Some(stdin) = world_stdin.as_mut() {
        // If the world is gone, its end is noticed where it is watched.
        let _ = writeln!(stdin, "{}", answer.encode()).and_then(|()| stdin.flush());
    }
}

/// End robot `robot`'s process (SIGKILL), on this machine or through its host's daemon, as a
/// `kill` fault would; the world then finds it gone.
fn end_robot(swarm: &mut Swarm, robot: u32, tick: u64) {
    // An order of its own for each robot ended so (no fault of the schedule has this index).
    let index = usize::MAX - robot as usize;
    if let Err(e) = inject(swarm, index, "kill", tick, 0.0, &[robot]) {
        tracing::warn!(robot, "cannot end the robot's process: {e:#}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use world_process::control;

    fn follow() -> (mpsc::Sender<String>, Follow) {
        let (tx, rx) = mpsc::channel();
        (tx, Follow::new(rx, Progress::new(ProgressMode::Quiet, 100), control::STUCK_AFTER))
    }

    #[test]
    fn a_line_that_does_not_decode_is_skipped_and_the_next_report_comes_through() {
        let (tx, mut f) = follow();
        for line in ["iceoryx2 says hello", "progress 1 2", "progress 7 100 0.7 3.5"] {
            tx.send(line.into()).expect("open");
        }
        assert_eq!(f.next(Duration::from_secs(60)), Some(Report::Tick { tick: 7, ticks: 100, t: 0.7, rmse: 3.5 }));
        assert_eq!(f.progress.tick, 7);
        assert_eq!(f.next(Duration::ZERO), None);
    }

    #[test]
    fn silence_beyond_what_is_allowed_is_stuck_and_any_line_allows_stuck_after_again() {
        let (tx, mut f) = follow();
        assert_eq!(f.silence, control::STUCK_AFTER);
        f.expect_silence(Duration::ZERO);
        std::thread::sleep(Duration::from_millis(2));
        assert_eq!(f.stuck(), Some(Duration::ZERO));
        // Even a line the harness does not understand shows the world is alive.
        tx.send("???".into()).expect("open");
        assert_eq!(f.next(Duration::ZERO), None);
        assert_eq!(f.silence, control::STUCK_AFTER);
    }

    #[test]
    fn done_carries_the_worlds_figures() {
        let report = Report::Done { ended: Ended::Interrupted, misses: 4, tick_p50_ms: 1.5, tick_p99_ms: 2.5, tick_max_ms: 9.0 };
        let done = Done::of(&report).expect("a done");
        assert_eq!((done.ended, done.misses), (Ended::Interrupted, 4));
        assert_eq!(done.ticks, TickTimes { p50_ms: 1.5, p99_ms: 2.5, max_ms: 9.0 });
        assert!(Done::of(&Report::Heartbeat).is_none());
    }
}
