"""The wire layouts are the Rust ones: names, iceoryx2 type names, sizes, alignments and
every field's offset and size (`vectors/wire.json`, written from the Rust types by
`agent/tests/python.rs`)."""

import ctypes
import json
import pathlib
import unittest

from gyreswarm_agent import wire

VECTORS = pathlib.Path(__file__).parent / "vectors"


class WireLayouts(unittest.TestCase):
    def test_every_layout_is_the_rust_one(self):
        rust = json.loads((VECTORS / "wire.json").read_text())
        self.assertEqual(wire.PROTOCOL_VERSION, rust["protocol_version"])
        self.assertEqual(sorted(wire.LAYOUTS), sorted(l["name"] for l in rust["layouts"]))
        for layout in rust["layouts"]:
            cls = wire.LAYOUTS[layout["name"]]
            with self.subTest(layout=layout["name"]):
                self.assertEqual(cls.type_name(), layout["type_name"])
                self.assertEqual(ctypes.sizeof(cls), layout["size"])
                self.assertEqual(ctypes.alignment(cls), layout["align"])
                self.assertEqual([f[0] for f in cls._fields_], [f["name"] for f in layout["fields"]])
                for f in layout["fields"]:
                    self.assertEqual((getattr(cls, f["name"]).offset, getattr(cls, f["name"]).size), (f["offset"], f["size"]), f["name"])

    def test_a_request_carries_this_process_and_the_protocol_version(self):
        import os

        w = wire.to_world(wire.TO_WORLD_COMMAND, 7, 12, mode=3, u=(1.5, -2.0))
        self.assertEqual((w.kind, w.pid, w.version, w.command.robot, w.command.tick, w.command.mode), (3, os.getpid(), wire.PROTOCOL_VERSION, 7, 12, 3))
        self.assertEqual(list(w.command.u), [1.5, -2.0])
        self.assertGreater(w.command.sent_ns, 0)


if __name__ == "__main__":
    unittest.main()
