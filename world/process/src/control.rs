//! The control channel between the harness and the world process: one line per message, the
//! world's `Report`s on its stdout and the harness's `Answer`s on its stdin. Both ends use this
//! one enum pair with its one encoder and decoder, so the two can never drift apart.
//!
//! Liveness: the world says something at least every `HEARTBEAT_EVERY` (a `Heartbeat` when it
//! has nothing else to say, also from inside its waits for the robots), so the harness can
//! declare a world that says nothing for `stuck_after(N)` stuck, whatever the deadlines are.
//! Two waits are exempt: connecting (the harness applies its own, longer limit) and a fault
//! the world announced and waits for the harness to carry out (the harness is the one busy).

use std::time::Duration;

/// How often the world speaks at the least, once connected.
pub const HEARTBEAT_EVERY: Duration = Duration::from_millis(250);

/// How long a connected world may say nothing before the harness declares it stuck: one
/// heartbeat period plus a second for a busy machine (but see `stuck_after`).
pub const STUCK_AFTER: Duration = Duration::from_millis(1250);

/// The stuck rule for a swarm of `robots`: `STUCK_AFTER`, or 3 ms per robot when that is
/// longer (6 s at N = 2000). With thousands of robot processes runnable at once on a few
/// cores (the first auction, when every robot joins its bus), a healthy world can wait that
/// long for the CPU to say its next heartbeat: at N = 2000, 2 of 14 profile runs were ended
/// as stuck under a flat 1.25 s, and with the blackboard link (whose robots reach the first
/// auction closer together) 2 of about 35 under 1.25 ms per robot, while that tick itself
/// took up to 3.9 s in runs that completed.
pub fn stuck_after(robots: u32) -> Duration {
    STUCK_AFTER.max(Duration::from_millis(3) * robots)
}

/// How a run ended, as the world's `done` says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    Completed,
    Interrupted,
}

/// World -> harness.
#[derive(Debug, Clone, PartialEq)]
pub enum Report {
    /// The tick clock exists: robots may start (each waits on it until the world has made its
    /// link, `cellbus::ipc::link`).
    Ready,
    /// Every robot has said hello, `ms` after the world made the last robot's link and the
    /// cells' services.
    Connected { ms: u64 },
    /// Robot `robot`'s process was found dead in tick `tick`.
    Lost { robot: u32, tick: u64 },
    /// Robot `robot` is not taken into the run (`why`: it said another protocol version, or
    /// the harness found it absent); it drifts with u = 0 from the start, and its process,
    /// if it runs, is the harness's to end.
    Refused { robot: u32, why: String },
    /// Robot `robot` missed `misses` command deadlines in a row: it hangs, and the harness
    /// ends its process (the world then finds it gone, as any dead robot).
    Hung { robot: u32, misses: u64 },
    /// Tick `tick` of `ticks` is done, at simulation time `t`, with that RMSE.
    Tick { tick: u64, ticks: u64, t: f64, rmse: f64 },
    /// Fault `index` of the schedule (its kind's name, `seconds` its duration where it has
    /// one) is due before tick `tick` and hits `robots`: carry it out and answer `Go`.
    Fault { index: usize, kind: String, tick: u64, seconds: f64, robots: Vec<u32> },
    /// Nothing new; the world is alive.
    Heartbeat,
    /// The results are written; the robots are told to stop next.
    Done { ended: Ended, misses: u64, tick_p50_ms: f64, tick_p99_ms: f64, tick_max_ms: f64 },
}

/// Harness -> world.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Answer {
    /// Fault `index` is carried out; it hit `hit` (those of its robots whose process ran).
    Go { index: usize, hit: Vec<u32> },
    /// While the robots connect: robot `robot` will not (its program could not be started, or
    /// its process ended before it said hello), `why`.
    Absent { robot: u32, why: String },
}

/// `text` on one line, for a field that runs to the end of a control line.
fn one_line(text: &str) -> String {
    let line: String = text.chars().map(|c| if c.is_control() { ' ' } else { c }).collect();
    if line.trim().is_empty() { "-".to_string() } else { line.trim().to_string() }
}

/// A line the other end cannot have meant.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("not a control line: `{line}` ({why})")]
pub struct ControlError {
    pub line: String,
    pub why: &'static str,
}

fn robots_text(robots: &[u32]) -> String {
    if robots.is_empty() { "-".to_string() } else { robots.iter().map(u32::to_string).collect::<Vec<_>>().join(",") }
}

fn parse_robots(text: &str) -> Option<Vec<u32>> {
    if text == "-" {
        return Some(Vec::new());
    }
    text.split(',').map(|r| r.parse().ok()).collect()
}

impl Report {
    /// The line for this report (without the newline).
    pub fn encode(&self) -> String {
        match self {
            Report::Ready => "ready".to_string(),
            Report::Connected { ms } => format!("connected {ms}"),
            Report::Lost { robot, tick } => format!("lost {robot} {tick}"),
            Report::Refused { robot, why } => format!("refused {robot} {}", one_line(why)),
            Report::Hung { robot, misses } => format!("hung {robot} {misses}"),
            Report::Tick { tick, ticks, t, rmse } => format!("progress {tick} {ticks} {t} {rmse}"),
            Report::Fault { index, kind, tick, seconds, robots } => {
                format!("fault {index} {kind} {tick} {seconds} {}", robots_text(robots))
            }
            Report::Heartbeat => "heartbeat".to_string(),
            Report::Done { ended, misses, tick_p50_ms, tick_p99_ms, tick_max_ms } => {
                let ended = match ended {
                    Ended::Completed => "completed",
                    Ended::Interrupted => "interrupted",
                };
                format!("done {ended} {misses} {tick_p50_ms} {tick_p99_ms} {tick_max_ms}")
            }
        }
    }

    /// The report a line encodes.
    pub fn decode(line: &str) -> Result<Report, ControlError> {
        let bad = |why| ControlError { line: line.to_string(), why };
        let fields: Vec<&str> = line.split_whitespace().collect();
        let num = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).ok_or_else(|| bad("a number is missing or malformed"));
        let int = |i: usize| fields.get(i).and_then(|f| f.parse::<u64>().ok()).ok_or_else(|| bad("a count is missing or malformed"));
        let arity = |n: usize| if fields.len() == n { Ok(()) } else { Err(bad("wrong number of fields")) };
        match fields.first().copied() {
            Some("ready") => arity(1).map(|()| Report::Ready),
            Some("heartbeat") => arity(1).map(|()| Report::Heartbeat),
            Some("connected") => {
                arity(2)?;
                Ok(Report::Connected { ms: int(1)? })
            }
            Some("lost") => {
                arity(3)?;
                Ok(Report::Lost { robot: u32::try_from(int(1)?).map_err(|_| bad("robot id out of range"))?, tick: int(2)? })
            }
            Some("refused") if fields.len() >= 3 => {
                let robot = u32::try_from(int(1)?).map_err(|_| bad("robot id out of range"))?;
                let why = line.trim_start().splitn(3, char::is_whitespace).nth(2).unwrap_or("-").trim().to_string();
                Ok(Report::Refused { robot, why })
            }
            Some("hung") => {
                arity(3)?;
                Ok(Report::Hung { robot: u32::try_from(int(1)?).map_err(|_| bad("robot id out of range"))?, misses: int(2)? })
            }
            Some("progress") => {
                arity(5)?;
                Ok(Report::Tick { tick: int(1)?, ticks: int(2)?, t: num(3)?, rmse: num(4)? })
            }
            Some("fault") => {
                arity(6)?;
                let robots = parse_robots(fields[5]).ok_or_else(|| bad("the robots are not a comma-separated list of ids or -"))?;
                Ok(Report::Fault { index: int(1)? as usize, kind: fields[2].to_string(), tick: int(3)?, seconds: num(4)?, robots })
            }
            Some("done") => {
                arity(6)?;
                let ended = match fields[1] {
                    "completed" => Ended::Completed,
                    "interrupted" => Ended::Interrupted,
                    _ => return Err(bad("a run ends completed or interrupted")),
                };
                Ok(Report::Done { ended, misses: int(2)?, tick_p50_ms: num(3)?, tick_p99_ms: num(4)?, tick_max_ms: num(5)? })
            }
            _ => Err(bad("unknown report")),
        }
    }
}

impl Answer {
    /// The line for this answer (without the newline).
    pub fn encode(&self) -> String {
        match self {
            Answer::Go { index, hit } => format!("go {index} {}", robots_text(hit)),
            Answer::Absent { robot, why } => format!("absent {robot} {}", one_line(why)),
        }
    }

    /// The answer a line encodes.
    pub fn decode(line: &str) -> Result<Answer, ControlError> {
        let bad = |why| ControlError { line: line.to_string(), why };
        if let ["absent", robot, ..] = line.split_whitespace().collect::<Vec<_>>()[..] {
            let robot = robot.parse().map_err(|_| bad("the robot id is not a number"))?;
            let why = line.trim_start().splitn(3, char::is_whitespace).nth(2).unwrap_or("-").trim().to_string();
            return Ok(Answer::Absent { robot, why });
        }
        match line.split_whitespace().collect::<Vec<_>>()[..] {
            ["go", index, hit] => Ok(Answer::Go {
                index: index.parse().map_err(|_| bad("the fault index is not a number"))?,
                hit: parse_robots(hit).ok_or_else(|| bad("the robots are not a comma-separated list of ids or -"))?,
            }),
            _ => Err(bad("unknown answer")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stuck_rule_grows_with_the_swarm_beyond_about_four_hundred_robots() {
        assert_eq!(stuck_after(10), STUCK_AFTER);
        assert_eq!(stuck_after(400), STUCK_AFTER);
        assert_eq!(stuck_after(1000), Duration::from_secs(3));
        assert_eq!(stuck_after(2000), Duration::from_secs(6));
    }

    #[test]
    fn every_report_and_answer_decodes_to_itself() {
        let reports = [
            Report::Ready,
            Report::Connected { ms: 812 },
            Report::Lost { robot: 7, tick: 200 },
            Report::Refused { robot: 3, why: "it speaks protocol version 2, the world 3".into() },
            Report::Hung { robot: 9, misses: 20 },
            Report::Tick { tick: 10, ticks: 4500, t: 1.0000000000000002, rmse: 12.345678901234567 },
            Report::Fault { index: 2, kind: "restart".into(), tick: 300, seconds: 0.25, robots: vec![3, 9] },
            Report::Fault { index: 0, kind: "kill-world".into(), tick: 1, seconds: 0.0, robots: vec![] },
            Report::Heartbeat,
            Report::Done { ended: Ended::Interrupted, misses: 3, tick_p50_ms: 4.5, tick_p99_ms: 9.25, tick_max_ms: 31.0 },
        ];
        for r in reports {
            assert_eq!(Report::decode(&r.encode()), Ok(r.clone()), "{}", r.encode());
        }
        for a in [
            Answer::Go { index: 4, hit: vec![1, 2, 30] },
            Answer::Go { index: 0, hit: vec![] },
            Answer::Absent { robot: 12, why: "`python3 -m x` exited with code 1 before it said hello".into() },
        ] {
            assert_eq!(Answer::decode(&a.encode()), Ok(a.clone()));
        }
    }

    #[test]
    fn malformed_lines_are_errors_that_quote_the_line() {
        for line in ["", "readyy", "ready now", "connected", "connected x", "progress 1 2 3", "fault 1 kill 3 0 a,b", "done maybe 0 1 2 3"]
        {
            let e = Report::decode(line).expect_err(line);
            assert!(e.to_string().contains(&format!("`{line}`")), "{e}");
        }
        for line in ["go", "go x -", "go 1 2 3", "stop 1 -"] {
            assert!(Answer::decode(line).is_err(), "{line}");
        }
    }
}
