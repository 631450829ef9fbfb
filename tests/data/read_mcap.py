"""Read a gyreswarm `run.mcap` with the `mcap` package (an independent reader: not the Rust
crate that wrote it) and print what the end-to-end tests check, as one JSON object:

- `channels`: topic -> its schema's name and encoding and the message encoding;
- `schemas_ok`: every schema is JSON whose title is its name;
- `counts`: messages per topic, and `statistics`: the file's own per-channel counts;
- `digests`: per topic, a SHA-256 of its messages in file order with the wall-clock fields
  (`sent_ns`, `received_ns`) left out, and their log times: equal digests, equal recordings;
- `unique`: per robot topic, whether each (robot, tick) comes once;
- `fates`: per topic with a `fate`, how many of each; `delivered`: commands by `delivered`;
- `dropped_commands_missed`: every command a fault dropped is one the world missed;
- `log_time_sorted`: messages come in log-time order;
- `faults`: the `/faults` log lines.

Usage: python read_mcap.py RUN.mcap
"""

import hashlib
import json
import sys

from mcap.reader import make_reader

WALL_CLOCK = ("sent_ns", "received_ns")
ONCE_PER_ROBOT_TICK = ("/robots/samples", "/robots/commands", "/robots/bid_sets")


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        channels = {}
        schemas_ok = True
        for c in summary.channels.values():
            schema = summary.schemas[c.schema_id]
            channels[c.topic] = {"schema": schema.name, "schema_encoding": schema.encoding, "encoding": c.message_encoding}
            try:
                schemas_ok &= json.loads(schema.data).get("title") == schema.name
            except ValueError:
                schemas_ok = False
        statistics = {summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()}
        counts, digests, seen, unique, fates, delivered, faults = {}, {}, {}, {}, {}, {}, []
        dropped_commands_missed = True
        last_log_time, log_time_sorted = 0, True
        for _, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            data = json.loads(message.data)
            if message.log_time < last_log_time:
                log_time_sorted = False
            last_log_time = message.log_time
            counts[topic] = counts.get(topic, 0) + 1
            for k in WALL_CLOCK:
                data.pop(k, None)
            h = digests.setdefault(topic, hashlib.sha256())
            h.update(json.dumps(data, sort_keys=True).encode())
            h.update(str(message.log_time).encode())
            if topic in ONCE_PER_ROBOT_TICK:
                key = (data["robot"], data["tick"])
                s = seen.setdefault(topic, set())
                unique[topic] = unique.get(topic, True) and key not in s
                s.add(key)
            if "fate" in data:
                per = fates.setdefault(topic, {})
                per[data["fate"]] = per.get(data["fate"], 0) + 1
            if topic == "/robots/commands":
                delivered[data["delivered"]] = delivered.get(data["delivered"], 0) + 1
                if data["fate"] == "dropped" and data["delivered"] != "missed":
                    dropped_commands_missed = False
            if topic == "/faults":
                faults.append(data["message"])
    print(
        json.dumps(
            {
                "channels": channels,
                "schemas_ok": schemas_ok,
                "counts": counts,
                "statistics": statistics,
                "digests": {t: h.hexdigest() for t, h in digests.items()},
                "unique": unique,
                "fates": fates,
                "delivered": delivered,
                "dropped_commands_missed": dropped_commands_missed,
                "log_time_sorted": log_time_sorted,
                "faults": faults,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
