//! The JSON schemas of `run.mcap`'s channels, written inline as Foxglove's and Lichtblick's
//! JSON-schema readers take them (the root and every object typed `object` with its
//! `properties`, arrays with typed `items`, no `$ref`, no `null`), and the JSON messages of
//! Foxglove's well-known types the file uses (`foxglove.SceneUpdate`, `foxglove.Log`).

use serde::Serialize;
use serde_json::{Value, json};

fn int() -> Value {
    json!({ "type": "integer" })
}
fn num() -> Value {
    json!({ "type": "number" })
}
fn text() -> Value {
    json!({ "type": "string" })
}
fn flag() -> Value {
    json!({ "type": "boolean" })
}
fn object(title: &str, description: &str, properties: Value) -> Value {
    json!({ "title": title, "description": description, "type": "object", "properties": properties })
}
fn array(items: Value) -> Value {
    json!({ "type": "array", "items": items })
}

/// Every channel: its topic, its schema's name and the schema.
pub fn channels() -> Vec<(&'static str, &'static str, Value)> {
    let bid_in_set = object("gyreswarm.SetBid", "A bid as its cell's set delivered it", json!({ "robot": int(), "distance": num() }));
    vec![
        (
            "/robots/samples",
            "gyreswarm.Sample",
            object(
                "gyreswarm.Sample",
                "World -> robot, each tick: the robot's own position and the fluid velocity it measures there, as the robot got it (idle: the world quarantined it and sent no sample)",
                json!({
                    "tick": int(), "robot": int(), "t": num(), "x": num(), "y": num(), "flow_x": num(), "flow_y": num(),
                    "idle": flag(), "sent_ns": int(), "received_ns": int()
                }),
            ),
        ),
        (
            "/robots/commands",
            "gyreswarm.Command",
            object(
                "gyreswarm.Command",
                "Robot -> world, each tick: the control the robot decided, what the message faults made of it (fate: sent, dropped, delayed by delay_ms) and whether the world took it in time (delivered: in-time, missed); from: robot (its own record) or world (a robot that keeps none: what the world took)",
                json!({
                    "tick": int(), "robot": int(), "mode": text(), "ux": num(), "uy": num(), "fate": text(), "delay_ms": int(),
                    "delivered": text(), "from": text(), "sent_ns": int()
                }),
            ),
        ),
        (
            "/robots/bids",
            "gyreswarm.Bid",
            object(
                "gyreswarm.Bid",
                "Robot -> its cell's auctioneer, on auction ticks: the bid decided at bid_tick, what became of it at tick (fate: sent, dropped, delayed, duplicated, reordered, again, late, partitioned) and how many copies went out",
                json!({
                    "tick": int(), "robot": int(), "cell": int(), "round": int(), "bid_tick": int(), "distance": num(),
                    "fate": text(), "copies": int(), "delay_ticks": int(), "sent_ns": int()
                }),
            ),
        ),
        (
            "/robots/bid_sets",
            "gyreswarm.BidSet",
            object(
                "gyreswarm.BidSet",
                "Cell -> robot, at the tick after an auction: the round's bids as delivered to this robot (delivered false: no bid came in time; the robot decided alone)",
                json!({
                    "tick": int(), "robot": int(), "cell": int(), "round": int(), "delivered": flag(), "bids": array(bid_in_set),
                    "received_ns": int()
                }),
            ),
        ),
        (
            "/world/state",
            "gyreswarm.WorldState",
            object(
                "gyreswarm.WorldState",
                "The world every record period: RMSE, robots per cell against the desired counts, outside the workspace, each robot's position and the mode of its last command (none: no command taken)",
                json!({
                    "tick": int(), "t": num(), "rmse": num(), "population": array(int()), "desired": array(int()), "outside": int(),
                    "quarantined": int(), "x": array(num()), "y": array(num()), "mode": array(text())
                }),
            ),
        ),
        ("/scene/swarm", "foxglove.SceneUpdate", scene_update()),
        ("/scene/cells", "foxglove.SceneUpdate", scene_update()),
        ("/faults", "foxglove.Log", log()),
    ]
}

fn time() -> Value {
    object("Time", "", json!({ "sec": int(), "nsec": int() }))
}
fn vector3() -> Value {
    object("Vector3", "", json!({ "x": num(), "y": num(), "z": num() }))
}
fn pose() -> Value {
    object(
        "Pose",
        "",
        json!({ "position": vector3(), "orientation": object("Quaternion", "", json!({ "x": num(), "y": num(), "z": num(), "w": num() })) }),
    )
}
fn color() -> Value {
    object("Color", "", json!({ "r": num(), "g": num(), "b": num(), "a": num() }))
}

fn scene_update() -> Value {
    let sized = |title| object(title, "", json!({ "pose": pose(), "size": vector3(), "color": color() }));
    let line = object(
        "LinePrimitive",
        "",
        json!({
            "type": int(), "pose": pose(), "thickness": num(), "scale_invariant": flag(), "points": array(vector3()),
            "color": color(), "colors": array(color()), "indices": array(int())
        }),
    );
    let entity = object(
        "SceneEntity",
        "",
        json!({
            "timestamp": time(), "frame_id": text(), "id": text(), "lifetime": time(), "frame_locked": flag(),
            "metadata": array(object("KeyValuePair", "", json!({ "key": text(), "value": text() }))),
            "arrows": array(object("ArrowPrimitive", "", json!({ "pose": pose(), "color": color() }))),
            "cubes": array(sized("CubePrimitive")),
            "spheres": array(sized("SpherePrimitive")),
            "cylinders": array(sized("CylinderPrimitive")),
            "lines": array(line),
            "triangles": array(object("TriangleListPrimitive", "", json!({ "pose": pose(), "color": color() }))),
            "texts": array(object("TextPrimitive", "", json!({ "pose": pose(), "text": text(), "font_size": num(), "color": color() }))),
            "models": array(object("ModelPrimitive", "", json!({ "pose": pose(), "url": text() })))
        }),
    );
    object(
        "foxglove.SceneUpdate",
        "An update to the entities displayed in a 3D scene",
        json!({
            "deletions": array(object("SceneEntityDeletion", "", json!({ "timestamp": time(), "type": int(), "id": text() }))),
            "entities": array(entity)
        }),
    )
}

fn log() -> Value {
    object(
        "foxglove.Log",
        "A log message",
        json!({ "timestamp": time(), "level": int(), "message": text(), "name": text(), "file": text(), "line": int() }),
    )
}

/// Foxglove's `Time`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    pub fn of_ns(ns: u64) -> Time {
        Time { sec: (ns / 1_000_000_000) as u32, nsec: (ns % 1_000_000_000) as u32 }
    }
}

/// An RGBA colour, each 0..1.
pub type Rgba = [f64; 4];

fn color_json(c: Rgba) -> Value {
    json!({ "r": c[0], "g": c[1], "b": c[2], "a": c[3] })
}
fn identity_pose(x: f64, y: f64) -> Value {
    json!({ "position": { "x": x, "y": y, "z": 0.0 }, "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 } })
}

/// One entity of a scene, every primitive list present (empty where unused), so it is valid
/// against Foxglove's own schema too.
fn entity(at: Time, id: &str, spheres: Vec<Value>, lines: Vec<Value>) -> Value {
    json!({
        "timestamp": at, "frame_id": "world", "id": id, "lifetime": { "sec": 0, "nsec": 0 }, "frame_locked": false,
        "metadata": [], "arrows": [], "cubes": [], "spheres": spheres, "cylinders": [], "lines": lines, "triangles": [],
        "texts": [], "models": []
    })
}

/// The swarm at `at`: one sphere of diameter `size` per robot at its position, coloured.
pub fn swarm(at: Time, robots: impl Iterator<Item = ([f64; 2], Rgba)>, size: f64) -> Value {
    let spheres = robots
        .map(|(p, c)| json!({ "pose": identity_pose(p[0], p[1]), "size": { "x": size, "y": size, "z": size }, "color": color_json(c) }))
        .collect();
    json!({ "deletions": [], "entities": [entity(at, "swarm", spheres, Vec::new())] })
}

/// The cells' boundaries as one line list: `segments` are pairs of end points.
pub fn cells(at: Time, segments: &[([f64; 2], [f64; 2])], thickness: f64) -> Value {
    let points: Vec<Value> = segments.iter().flat_map(|(a, b)| [a, b]).map(|p| json!({ "x": p[0], "y": p[1], "z": 0.0 })).collect();
    let line = json!({
        "type": 2, "pose": identity_pose(0.0, 0.0), "thickness": thickness, "scale_invariant": false, "points": points,
        "color": color_json([0.2, 0.2, 0.2, 1.0]), "colors": [], "indices": []
    });
    json!({ "deletions": [], "entities": [entity(at, "cells", Vec::new(), vec![line])] })
}

/// A `foxglove.Log` message (level 3: warning, 4: error).
pub fn log_message(at: Time, level: u8, message: &str) -> Value {
    json!({ "timestamp": at, "level": level, "message": message, "name": "gyreswarm", "file": "", "line": 0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rules of Lichtblick's JSON-schema reader: the root and every object typed
    /// `object` with `properties`, every array with typed `items`, no `$ref`, no `null`.
    fn readable(v: &Value, at: &str) -> Result<(), String> {
        let ty = v.get("type").and_then(Value::as_str).ok_or(format!("{at}: no type"))?;
        if v.get("$ref").is_some() {
            return Err(format!("{at}: $ref"));
        }
        match ty {
            "object" => {
                let props = v.get("properties").and_then(Value::as_object).ok_or(format!("{at}: an object without properties"))?;
                props.iter().try_for_each(|(k, p)| readable(p, &format!("{at}.{k}")))
            }
            "array" => readable(v.get("items").ok_or(format!("{at}: an array without items"))?, &format!("{at}[]")),
            "integer" | "number" | "string" | "boolean" => Ok(()),
            other => Err(format!("{at}: type {other}")),
        }
    }

    #[test]
    fn every_schema_is_one_foxglove_and_lichtblick_can_read() {
        for (topic, name, schema) in channels() {
            assert_eq!(schema["title"], name, "{topic}");
            readable(&schema, topic).unwrap_or_else(|e| panic!("{e}"));
        }
    }

    /// Every field a message has, its schema names (at every depth).
    fn covered(message: &Value, schema: &Value, at: &str) {
        match message {
            Value::Object(m) => {
                let props = schema["properties"].as_object().unwrap_or_else(|| panic!("{at}: no properties"));
                for (k, v) in m {
                    let p = props.get(k).unwrap_or_else(|| panic!("{at}.{k} is not in the schema"));
                    covered(v, p, &format!("{at}.{k}"));
                }
            }
            Value::Array(items) => items.iter().for_each(|v| covered(v, &schema["items"], &format!("{at}[]"))),
            _ => {}
        }
    }

    #[test]
    fn the_scene_and_log_messages_fit_their_schemas() {
        let all = channels();
        let schema = |topic| all.iter().find(|c| c.0 == topic).map(|c| c.2.clone()).expect("channel");
        let at = Time::of_ns(1_500_000_000);
        assert_eq!((at.sec, at.nsec), (1, 500_000_000));
        covered(&swarm(at, [([1.0, 2.0], [1.0, 0.0, 0.0, 1.0])].into_iter(), 0.5), &schema("/scene/swarm"), "swarm");
        covered(&cells(at, &[([0.0, 0.0], [1.0, 0.0])], 0.1), &schema("/scene/cells"), "cells");
        covered(&log_message(at, 3, "robot 4 lost"), &schema("/faults"), "log");
    }
}
