//! The vectors the Python agent (`agent/gyreswarm-agent`) is checked against, computed here
//! from the Rust code itself: the wire layouts, the message faults' fates on many inputs, and
//! the auction controller's decisions over long runs of random samples and bid sets. Each
//! file in `agent/gyreswarm-agent/tests/vectors/` must be what this build computes (this test
//! fails when one is stale); `GYRESWARM_BLESS=1 cargo test -p agent --test python` writes
//! them. The Python tests then check that Python computes the same bits.

use std::path::PathBuf;
use std::sync::Arc;

use agent::{Controller, ControllerConfig};
use cellbus::fault::{BidFate, CommandFate, MessageFault, MessageFaultKind, MessageFaults};
use cellbus::{Bid, CellId, RobotId, Sample};
use cellmap::{CellMap, Pattern, Rect};
use serde_json::{Value, json};

fn vectors() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("gyreswarm-agent/tests/vectors")
}

/// Compare `value` with the file `name`, or write it there with GYRESWARM_BLESS=1.
fn check(name: &str, value: &Value) {
    let path = vectors().join(name);
    // Small files pretty, the long vectors compact.
    let text = if name == "wire.json" { serde_json::to_string_pretty(value) } else { serde_json::to_string(value) }.expect("json") + "\n";
    if std::env::var_os("GYRESWARM_BLESS").is_some() {
        std::fs::create_dir_all(vectors()).expect("vectors dir");
        std::fs::write(&path, &text).expect("write vectors");
        return;
    }
    let stored = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        stored == text,
        "{} is stale: the Rust side computes something else now; remake it with GYRESWARM_BLESS=1 cargo test -p agent --test python, and make the Python agent agree",
        path.display()
    );
}

/// SplitMix64: the inputs' own generator (any fixed one would do).
struct Gen(u64);

impl Gen {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn the_wire_layouts() {
    let layouts: Vec<Value> = cellbus::ipc::wire::layouts()
        .into_iter()
        .map(|l| {
            json!({
                "name": l.name,
                "type_name": l.type_name,
                "size": l.size,
                "align": l.align,
                "fields": l.fields.iter().map(|(name, offset, size)| json!({"name": name, "offset": offset, "size": size})).collect::<Vec<_>>(),
            })
        })
        .collect();
    check("wire.json", &json!({ "protocol_version": cellbus::PROTOCOL_VERSION, "layouts": layouts }));
}

#[test]
fn the_fates_of_messages() {
    let kinds = MessageFaultKind::ALL;
    let mut g = Gen(11);
    let mut cases = Vec::new();
    for case in 0..12u64 {
        let seed = g.next() >> (case % 3 * 20);
        let faults: Vec<MessageFault> = (0..1 + case % 3)
            .map(|i| {
                let kind = kinds[g.below(kinds.len() as u64) as usize];
                let from = g.below(50);
                let by_cell = kind == MessageFaultKind::Partition || g.below(4) == 0;
                MessageFault {
                    kind,
                    index: (i + case) as u32,
                    from,
                    until: from + 20 + g.below(200),
                    robots: if by_cell { Vec::new() } else { (0..40).filter(|_| g.below(3) == 0).collect() },
                    cell: by_cell.then(|| g.below(16) as u32),
                    p: [0.0, 0.25, 0.5, 0.9, 1.0][g.below(5) as usize],
                    delay: g.below(5),
                }
            })
            .collect();
        let mf = MessageFaults { seed, faults };
        let mut fates = Vec::new();
        for _ in 0..250 {
            let (robot, cell, tick) = (g.below(40) as u32, g.below(16) as u32, g.below(300));
            let here = (g.below(8) != 0).then_some(cell);
            let bid = match mf.bid(RobotId(robot), cell, tick) {
                BidFate::Send => json!(["send", 0]),
                BidFate::Drop => json!(["drop", 0]),
                BidFate::Delay(k) => json!(["delay", k]),
                BidFate::Duplicate => json!(["duplicate", 0]),
                BidFate::Reorder => json!(["reorder", 0]),
            };
            let command = match mf.command(RobotId(robot), here, tick) {
                CommandFate::Send => json!(["send", 0]),
                CommandFate::Spoil => json!(["spoil", 0]),
                CommandFate::Delay(ms) => json!(["delay", ms]),
            };
            fates.push(json!({
                "robot": robot, "cell": cell, "here": here, "tick": tick,
                "partitioned": mf.partitioned(cell, tick), "bid": bid, "command": command,
            }));
        }
        cases.push(json!({ "message_faults": serde_json::to_value(&mf).expect("faults"), "fates": fates }));
    }
    check("faults.json", &json!({ "cases": cases }));
}

/// Bids as JSON, every double exactly (serde_json writes the shortest text that reads back
/// to the same bits).
fn bid_json(b: &Bid) -> Value {
    json!({"robot": b.robot.0, "cell": b.cell.0, "tick": b.tick, "round": b.round, "distance": b.distance})
}

#[test]
fn the_auction_controllers_decisions() {
    let bounds = Rect { x0: 0.0, y0: 0.0, x1: 80.0, y1: 80.0 };
    let map = Arc::new(CellMap::grid(4, 4, bounds).expect("grid"));
    let robots = 40u32;
    let desired: Arc<[u32]> = cellmap::desired_counts(Pattern::Ring, &map, robots).expect("ring").into();
    let config = ControllerConfig { t_a: 1.0, t_c: 0.6, ..ControllerConfig::default() };
    let control_dt = 0.1;
    let mut g = Gen(5);
    let mut runs = Vec::new();
    for robot in 0..4u32 {
        let mut controller =
            Controller::new(RobotId(robot), &config, control_dt, Arc::clone(&map), Arc::clone(&desired), None).expect("auction");
        let mut pos = [g.unit() * 80.0, g.unit() * 80.0];
        let mut last_bid: Option<Bid> = None;
        let mut steps = Vec::new();
        for tick in 0..300u64 {
            // A random walk that crosses cells, the walls and, now and then, jumps.
            for p in &mut pos {
                *p += (g.unit() - 0.5) * 3.0;
                if g.below(200) == 0 {
                    *p = g.unit() * 90.0 - 5.0;
                }
            }
            let flow = match g.below(10) {
                0 => [0.0, 0.0],
                1 => [1e-12, -1e-12],
                _ => [(g.unit() - 0.5) * 3.0, (g.unit() - 0.5) * 3.0],
            };
            let sample = Sample { robot: RobotId(robot), tick, t: tick as f64 * control_dt, pos, flow };
            // The tick after an auction: the round's set of the cell bid in, own bid among
            // others, now and then with a duplicate, a stale bid or a bid of another cell.
            let mut bids = Vec::new();
            if let Some(own) = last_bid.take() {
                if g.below(10) != 0 {
                    bids.push(own);
                }
                for other in 0..robots {
                    if other != robot && g.below(3) == 0 {
                        let distance = if g.below(50) == 0 { f64::NAN } else { g.unit() * 10.0 - 0.5 };
                        bids.push(Bid { robot: RobotId(other), cell: own.cell, tick: own.tick, round: own.round, distance });
                        if g.below(20) == 0 {
                            bids.push(Bid {
                                robot: RobotId(other),
                                cell: own.cell,
                                tick: own.tick,
                                round: own.round,
                                distance: distance * 0.5,
                            });
                        }
                    }
                }
                if g.below(5) == 0 {
                    bids.push(Bid {
                        robot: RobotId(robots + 1),
                        cell: CellId((own.cell.0 + 1) % 16),
                        tick: own.tick,
                        round: own.round,
                        distance: 0.1,
                    });
                    bids.push(Bid { robot: RobotId(robots + 2), cell: own.cell, tick: own.tick, round: own.round + 1, distance: 0.1 });
                }
                bids.sort_by_key(|b| b.robot);
            }
            let out = controller.step(&sample, &bids);
            last_bid = out.bid;
            steps.push(json!({
                "tick": tick, "pos": pos, "flow": flow,
                "bids": bids.iter().map(bid_json).collect::<Vec<_>>(),
                "command": {"mode": out.command.mode as u32, "u": out.command.u, "tick": out.command.tick},
                "bid": out.bid.as_ref().map(bid_json),
            }));
        }
        runs.push(json!({ "robot": robot, "steps": steps }));
    }
    let spec = json!({
        "cols": 4, "rows": 4, "bounds": bounds, "desired": desired.to_vec(), "control_dt": control_dt,
        "controller": serde_json::to_value(&config).expect("config"),
    });
    check("auction.json", &json!({ "spec": spec, "runs": runs }));
}
