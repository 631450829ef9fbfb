//! Which program runs which robots: the scenario's `[[agent]]` tables.
//!
//! A table names a program (and its first arguments), the robots it runs (by id, as a
//! fraction of the swarm, or by the cells they start in) and, optionally, the policy those
//! robots run and its own settings. Robots no table names run the built-in `agent` with the
//! `[controller]` table. Two tables may not name one robot. `harness run --agent 'COMMAND'`
//! replaces the tables with one that gives every robot that program (`AgentTable::every`).
//!
//! A table without `program` runs the built-in controller with its own policy and settings:
//! the built-in `agent` in a multi-process run, this process in an in-process run. A table
//! with one needs a multi-process run.

use std::path::Path;

use agent::{ControllerConfig, Policy};
use cellmap::CellId;
use serde::{Deserialize, Serialize};

/// One `[[agent]]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentTable {
    /// The program each of these robots runs, one process per robot: a path (relative to the
    /// scenario file's directory when it holds a `/`) or a name looked up on `PATH`. None: the
    /// built-in controller. The harness appends `--spec FILE --robot ID --world-pid PID`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub program: Option<String>,
    /// The program's first arguments, before the ones the harness appends.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub args: Vec<String>,
    /// These robots: ids, each a number or a range `"A..B"` (B not included).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ids: Option<Ids>,
    /// This share of the swarm, in (0, 1]: floor(N x fraction) robots spread evenly over the
    /// ids (robot i is taken when floor((i + 1) f) > floor(i f)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fraction: Option<f64>,
    /// The robots that start in these cells.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cells: Option<Vec<u32>>,
    /// The policy these robots run; default `[controller].policy`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<Policy>,
    /// The policy's own settings; default `[controller.settings]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settings: Option<serde_json::Map<String, serde_json::Value>>,
}

/// Robot ids as a scenario writes them: numbers and ranges `"A..B"`, kept sorted and unique.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Ids(pub Vec<u32>);

impl Serialize for Ids {
    /// Runs of three or more as `"A..B"`, the rest as numbers.
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let spans = spans(&self.0);
        let mut seq = serializer.serialize_seq(None)?;
        for [a, b] in spans {
            if b - a >= 3 {
                seq.serialize_element(&format!("{a}..{b}"))?;
            } else {
                for id in a..b {
                    seq.serialize_element(&i64::from(id))?;
                }
            }
        }
        seq.end()
    }
}

impl<'de> Deserialize<'de> for Ids {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Ids, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Entry {
            One(i64),
            Span(String),
        }
        let entries = Vec::<Entry>::deserialize(deserializer)?;
        let mut ids = Vec::new();
        let limit = i64::from(crate::MAX_ROBOTS);
        for e in entries {
            match e {
                Entry::One(id) if (0..limit).contains(&id) => ids.push(id as u32),
                Entry::One(id) => return Err(serde::de::Error::custom(format!("robot id {id} is not one of 0..{limit}"))),
                Entry::Span(text) => {
                    let bad =
                        || serde::de::Error::custom(format!("`{text}` is not a range of robot ids \"A..B\" (B above A, e.g. \"0..100\")"));
                    let (a, b) = text.split_once("..").ok_or_else(bad)?;
                    let (a, b) = (a.trim().parse::<u32>().map_err(|_| bad())?, b.trim().parse::<u32>().map_err(|_| bad())?);
                    if b <= a || i64::from(b) > limit {
                        return Err(bad());
                    }
                    ids.extend(a..b);
                }
            }
        }
        ids.sort_unstable();
        ids.dedup();
        Ok(Ids(ids))
    }
}

/// Sorted ids as half-open spans `[first, end)`.
pub fn spans(ids: &[u32]) -> Vec<[u32; 2]> {
    let mut out: Vec<[u32; 2]> = Vec::new();
    for &id in ids {
        match out.last_mut() {
            Some(last) if last[1] == id => last[1] = id + 1,
            _ => out.push([id, id + 1]),
        }
    }
    out
}

impl AgentTable {
    /// The one table `--agent 'COMMAND'` stands for: every robot runs `words` (the program and
    /// its first arguments) with `[controller]`.
    pub fn every(words: &[String]) -> AgentTable {
        let (program, args) = match words {
            [program, args @ ..] => (Some(program.clone()), args.to_vec()),
            [] => (None, Vec::new()),
        };
        AgentTable { program, args, ids: None, fraction: Some(1.0), cells: None, policy: None, settings: None }
    }

    /// The program and its first arguments, as one line for messages and records (quoted as
    /// a shell would read it back).
    pub fn command_line(&self) -> Option<String> {
        self.program.as_ref().map(|p| shell_words::join(std::iter::once(p).chain(&self.args)))
    }

    /// `[controller]` with this table's policy and settings.
    pub fn controller(&self, base: &ControllerConfig) -> ControllerConfig {
        let mut c = base.clone();
        if let Some(p) = &self.policy {
            c.policy = p.clone();
        }
        if let Some(s) = &self.settings {
            c.settings = s.clone();
        }
        c
    }

    /// Whether robot `robot` of `robots` is this table's, given the cell it starts in.
    fn takes(&self, robot: u32, start: Option<CellId>) -> bool {
        if let Some(ids) = &self.ids {
            return ids.0.binary_search(&robot).is_ok();
        }
        if let Some(f) = self.fraction {
            let (i, next) = (f64::from(robot) * f, f64::from(robot + 1) * f);
            return next.floor() > i.floor();
        }
        if let Some(cells) = &self.cells {
            return start.is_some_and(|c| cells.contains(&c.0));
        }
        false
    }

    /// A relative program path with a `/` is taken from `dir` (the scenario file's
    /// directory), so the run directory's copy of the scenario starts the same program.
    pub(crate) fn anchor(&mut self, dir: &Path) {
        if let Some(p) = &self.program
            && p.contains('/')
            && Path::new(p).is_relative()
        {
            self.program = Some(dir.join(p).display().to_string());
        }
    }

    /// What is wrong with this table on its own: (field, value, what is allowed).
    pub(crate) fn check(&self, robots: u32, cells: usize) -> Result<(), (String, String, String)> {
        let chosen = [self.ids.is_some(), self.fraction.is_some(), self.cells.is_some()].iter().filter(|&&b| b).count();
        if chosen != 1 {
            return Err((
                "ids/fraction/cells".into(),
                format!("{chosen} given"),
                "give exactly one of `ids` (robot ids and \"A..B\" ranges), `fraction` (a share of the swarm) or `cells` (the cells the robots start in)".into(),
            ));
        }
        if let Some(p) = &self.program
            && p.trim().is_empty()
        {
            return Err((
                "program".into(),
                format!("{p:?}"),
                "name the program (a path or a name on PATH), or leave it out for the built-in agent".into(),
            ));
        }
        if self.program.is_none() && !self.args.is_empty() {
            return Err(("args".into(), format!("{:?}", self.args), "arguments are for a `program`; the built-in agent takes none".into()));
        }
        if let Some(ids) = &self.ids {
            if ids.0.is_empty() {
                return Err(("ids".into(), "[]".into(), "list at least one robot id".into()));
            }
            if let Some(&id) = ids.0.iter().find(|&&id| id >= robots) {
                return Err(("ids".into(), id.to_string(), format!("robots are numbered 0..{robots}")));
            }
        }
        if let Some(f) = self.fraction
            && !(f.is_finite() && f > 0.0 && f <= 1.0)
        {
            return Err(("fraction".into(), f.to_string(), "must lie in (0, 1]".into()));
        }
        if let Some(list) = &self.cells {
            if list.is_empty() {
                return Err(("cells".into(), "[]".into(), "list at least one cell".into()));
            }
            if let Some(&c) = list.iter().find(|&&c| c as usize >= cells) {
                return Err(("cells".into(), c.to_string(), format!("cells are numbered 0..{cells}")));
            }
        }
        Ok(())
    }
}

/// Two tables that name one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Overlap {
    pub first: usize,
    pub second: usize,
    pub robot: u32,
}

/// Robot by robot, the table that runs it (None: the built-in agent with `[controller]`).
/// `start` is each robot's starting cell (only `cells` tables read it).
pub fn assign(tables: &[AgentTable], robots: u32, start: &[Option<CellId>]) -> Result<Vec<Option<usize>>, Overlap> {
    let mut of = vec![None; robots as usize];
    for (t, table) in tables.iter().enumerate() {
        for r in 0..robots {
            if !table.takes(r, start.get(r as usize).copied().flatten()) {
                continue;
            }
            match of[r as usize] {
                Some(first) => return Err(Overlap { first, second: t, robot: r }),
                None => of[r as usize] = Some(t),
            }
        }
    }
    Ok(of)
}

/// Which program each robot ran, as `summary.json` says it: one entry per program, in table
/// order after the built-in one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentGroup {
    /// The `[[agent]]` table (its index), or None for the robots no table names.
    pub table: Option<usize>,
    /// The program and its first arguments; None: the built-in controller (the `agent`
    /// program, or this process in an in-process run).
    pub program: Option<String>,
    /// The policy these robots ran.
    pub policy: String,
    /// How many robots.
    pub count: u32,
    /// Their ids, as half-open spans `[first, end)`.
    pub robots: Vec<[u32; 2]>,
}

/// `assign`'s result as groups: the built-in robots first (if any), then each table's.
pub fn groups(tables: &[AgentTable], base: &ControllerConfig, of: &[Option<usize>]) -> Vec<AgentGroup> {
    let group = |t: Option<usize>| {
        let ids: Vec<u32> = of.iter().enumerate().filter(|(_, x)| **x == t).map(|(r, _)| r as u32).collect();
        let (program, policy) = match t {
            None => (None, base.policy.name().to_string()),
            Some(t) => (tables[t].command_line(), tables[t].controller(base).policy.name().to_string()),
        };
        AgentGroup { table: t, program, policy, count: ids.len() as u32, robots: spans(&ids) }
    };
    std::iter::once(None).chain((0..tables.len()).map(Some)).map(group).filter(|g| g.count > 0 || g.table.is_some()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> AgentTable {
        toml::from_str(text).expect("a table")
    }

    #[test]
    fn ids_read_numbers_and_ranges_and_write_runs_back_as_ranges() {
        let t = table("ids = [7, \"0..3\", 5, \"10..14\", 2]");
        assert_eq!(t.ids, Some(Ids(vec![0, 1, 2, 5, 7, 10, 11, 12, 13])));
        let text = toml::to_string(&t).expect("toml");
        assert!(text.contains("\"0..3\"") && text.contains("\"10..14\"") && text.contains(", 5, 7,"), "{text}");
        assert_eq!(table(&text), t);
        for bad in ["ids = [\"3..3\"]", "ids = [\"a..b\"]", "ids = [-1]", "ids = [\"0..200000\"]", "ids = [1.5]"] {
            assert!(toml::from_str::<AgentTable>(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_fraction_spreads_its_robots_evenly_over_the_ids() {
        let t = table("fraction = 0.5");
        let of = assign(std::slice::from_ref(&t), 10, &[]).expect("no overlap");
        let picked: Vec<usize> = of.iter().enumerate().filter(|(_, x)| x.is_some()).map(|(r, _)| r).collect();
        assert_eq!(picked, [1, 3, 5, 7, 9]);
        let quarter = assign(&[table("fraction = 0.25")], 200, &[]).expect("no overlap");
        assert_eq!(quarter.iter().filter(|x| x.is_some()).count(), 50);
        let all = assign(&[table("fraction = 1.0")], 7, &[]).expect("no overlap");
        assert!(all.iter().all(|x| *x == Some(0)));
    }

    #[test]
    fn cells_take_the_robots_that_start_there_and_overlaps_name_both_tables() {
        let start = [Some(CellId(0)), Some(CellId(3)), None, Some(CellId(3))];
        let of = assign(&[table("cells = [3]"), table("ids = [0]")], 4, &start).expect("disjoint");
        assert_eq!(of, [Some(1), Some(0), None, Some(0)]);
        let e = assign(&[table("cells = [3]"), table("ids = [2, 3]")], 4, &start).expect_err("robot 3 twice");
        assert_eq!(e, Overlap { first: 0, second: 1, robot: 3 });
    }

    #[test]
    fn groups_say_which_program_and_policy_each_robot_ran() {
        let tables = [table("program = \"py\"\nargs = [\"-m\", \"g\"]\nids = [\"2..4\"]\npolicy = \"passive\"")];
        let of = assign(&tables, 5, &[]).expect("ok");
        let g = groups(&tables, &ControllerConfig::default(), &of);
        assert_eq!(g.len(), 2);
        assert_eq!((g[0].table, g[0].program.as_deref(), g[0].policy.as_str(), g[0].count), (None, None, "auction", 3));
        assert_eq!(g[0].robots, [[0, 2], [4, 5]]);
        assert_eq!(
            (g[1].table, g[1].program.as_deref(), g[1].policy.as_str(), g[1].robots.clone()),
            (Some(0), Some("py -m g"), "passive", vec![[2, 4]])
        );
    }

    #[test]
    fn a_table_gives_exactly_one_choice_of_robots_and_sensible_values() {
        let cases: [(&str, &str); 7] = [
            ("program = \"x\"", "exactly one of"),
            ("ids = [1]\nfraction = 0.5", "exactly one of"),
            ("fraction = 0", "(0, 1]"),
            ("fraction = 1.5", "(0, 1]"),
            ("ids = [40]", "0..40"),
            ("cells = [16]", "0..16"),
            ("args = [\"-v\"]\nids = [1]", "for a `program`"),
        ];
        for (text, needle) in cases {
            let (field, value, allowed) = table(text).check(40, 16).expect_err(text);
            let all = format!("{field} {value} {allowed}");
            assert!(all.contains(needle), "{text}: {all}");
        }
        assert!(table("program = \"x\"\nfraction = 0.5").check(40, 16).is_ok());
    }
}
