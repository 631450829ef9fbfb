//! Fuzz-style robustness of everything a user types: a few hundred generated scenario files
//! (valid ones with fields set to adversarial values, truncated and garbled ones) and fault
//! schedules. Each must be accepted or refused with a message naming the source; none may
//! panic, and an accepted one must build its world. Deterministic: the cases come from a
//! fixed seed.

use std::panic::{AssertUnwindSafe, catch_unwind};

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use scenario::{Overrides, parse, validate};

const FIELDS: [&str; 32] = [
    "seed",
    "robots",
    "t_end",
    "record_every_s",
    "snapshot_every_s",
    "desired",
    "initial",
    "initial.cells",
    "flow.kind",
    "flow.A",
    "flow.s",
    "flow.mu",
    "flow.eps",
    "flow.omega",
    "flow.cols",
    "flow.rows",
    "noise.I",
    "noise.scheme",
    "noise.measurement_std",
    "physics.dt_s",
    "physics.substeps",
    "physics.boundary",
    "controller.policy",
    "controller.T_a",
    "controller.T_c",
    "controller.c",
    "controller.d_min",
    "controller.flow_floor",
    "controller.baseline.speed",
    "controller.baseline.kp",
    "name",
    "nonsense",
];

const VALUES: [&str; 30] = [
    "0",
    "-1",
    "1",
    "3",
    "17",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-inf",
    "0.5",
    "1e-300",
    "9223372036854775807",
    "-9223372036854775808",
    "\"\"",
    "\"ring\"",
    "\"no-such\"",
    "true",
    "[]",
    "[1, 2]",
    "[-1]",
    "[\"a\"]",
    "{ cells = [0] }",
    "{ cells = [] }",
    "{ a = 1 }",
    "\"uniform\"",
    "\"reflect\"",
    "\"euler-maruyama\"",
    "[0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 500]",
    "{}",
];

/// Parse, validate and build `text` with `faults`; a refusal must name `source`.
fn check(source: &str, text: &str, faults: &[String]) -> bool {
    let overrides = Overrides { faults: faults.to_vec(), ..Overrides::default() };
    let outcome = catch_unwind(AssertUnwindSafe(|| match parse(source, text, &overrides) {
        Ok(s) => match validate(source, &s) {
            // Keep the world small enough to build: the check is that it builds, not how fast.
            Ok(()) if s.robots <= 20_000 && u64::from(s.flow.cols) * u64::from(s.flow.rows) <= 10_000 => {
                s.setup().map(|_| true).map_err(|e| e.to_string())
            }
            Ok(()) => Ok(true),
            Err(e) => Err(e.to_string()),
        },
        Err(e) => Err(e.to_string()),
    }));
    match outcome {
        Ok(Ok(_)) => true,
        Ok(Err(message)) => {
            assert!(
                message.contains(source) || message.starts_with("--fault") || message.contains("--set"),
                "the message does not name `{source}`: {message}\n--- input:\n{text}\nfaults: {faults:?}"
            );
            false
        }
        Err(_) => panic!("panicked on:\n{text}\nfaults: {faults:?}"),
    }
}

#[test]
fn adversarial_field_values_are_accepted_or_refused_never_a_panic() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(20261214);
    let (mut accepted, mut refused) = (0, 0);
    for case in 0..300 {
        let mut text = String::from("robots = 40\nt_end = 20.0\n");
        for _ in 0..rng.random_range(1..4) {
            let field = FIELDS[rng.random_range(0..FIELDS.len())];
            let value = VALUES[rng.random_range(0..VALUES.len())];
            // Dotted keys as inline tables of their own line: `flow.A = 3` is valid TOML.
            text.push_str(&format!("{field} = {value}\n"));
        }
        if check(&format!("case{case}.toml"), &text, &[]) {
            accepted += 1;
        } else {
            refused += 1;
        }
    }
    // The generator reaches both sides.
    assert!(accepted > 5 && refused > 100, "accepted {accepted}, refused {refused}");
}

#[test]
fn truncated_and_garbled_files_are_refused_with_the_file_named() {
    let base = "name = \"x\"\nrobots = 40\nt_end = 20.0\ndesired = \"block\"\n[flow]\nA = 0.5\neps = 2.0\n[controller]\nT_a = 10.0\nT_c = 5.0\n\
                [[fault]]\nkind = \"kill\"\nat = 5.0\nfraction = 0.2\n";
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
    for case in 0..200 {
        let mut bytes = base.as_bytes().to_vec();
        match case % 3 {
            0 => bytes.truncate(rng.random_range(0..bytes.len())),
            1 => {
                for _ in 0..rng.random_range(1..4) {
                    let at = rng.random_range(0..bytes.len());
                    let junk = b"=[]{}\"'#\n.,x0-";
                    bytes[at] = junk[rng.random_range(0..junk.len())];
                }
            }
            _ => {
                let at = rng.random_range(0..bytes.len());
                bytes.splice(at..at, b"\n[flow]\n".iter().copied());
            }
        }
        let text = String::from_utf8_lossy(&bytes).into_owned();
        check(&format!("garbled{case}.toml"), &text, &[]);
    }
}

#[test]
fn generated_fault_schedules_are_accepted_or_refused_never_a_panic() {
    const KINDS: [&str; 13] = [
        "kill",
        "stall",
        "exit",
        "restart",
        "drop-bids",
        "delay-bids",
        "duplicate-bids",
        "reorder-bids",
        "drop-commands",
        "delay-commands",
        "partition",
        "boom",
        "",
    ];
    const KEYS: [&str; 11] = ["at", "robots", "fraction", "cell", "for", "until", "p", "ticks", "ms", "speed", ""];
    const ARGS: [&str; 12] = ["0", "5", "19.9", "20", "-1", "0.3", "2", "1,2,3", "39", "40", "nan", "x"];
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(99);
    let (mut accepted, mut refused) = (0, 0);
    for case in 0..300 {
        // Mostly well-formed (a kind, a time and a target), then random extra keys.
        let mut fault = KINDS[rng.random_range(0..KINDS.len())].to_string();
        if rng.random_range(0..4) > 0 {
            let target = ["robots=1,2", "fraction=0.25", "cell=3"][rng.random_range(0..3)];
            fault.push_str(&format!(":at=5:{target}"));
        }
        for _ in 0..rng.random_range(0..3) {
            fault.push_str(&format!(":{}={}", KEYS[rng.random_range(0..KEYS.len())], ARGS[rng.random_range(0..ARGS.len())]));
        }
        if check(&format!("faults{case}.toml"), "robots = 40\nt_end = 20.0\n", &[fault]) {
            accepted += 1;
        } else {
            refused += 1;
        }
    }
    assert!(accepted > 20 && refused > 100, "accepted {accepted}, refused {refused}");
}
