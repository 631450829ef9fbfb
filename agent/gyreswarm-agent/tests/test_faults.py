"""The message faults' fates are the Rust function's, on thousands of inputs
(`vectors/faults.json`, from `cellbus::fault` by `agent/tests/python.rs`)."""

import json
import pathlib
import unittest

from gyreswarm_agent import faults
from gyreswarm_agent.messages import Bid

VECTORS = pathlib.Path(__file__).parent / "vectors"


class Fates(unittest.TestCase):
    def test_every_fate_is_the_rust_ones(self):
        cases = json.loads((VECTORS / "faults.json").read_text())["cases"]
        checked = hit = 0
        for i, case in enumerate(cases):
            mf = faults.MessageFaults(case["message_faults"])
            for f in case["fates"]:
                with self.subTest(case=i, robot=f["robot"], cell=f["cell"], tick=f["tick"]):
                    self.assertEqual(list(mf.bid(f["robot"], f["cell"], f["tick"])), f["bid"])
                    self.assertEqual(list(mf.command(f["robot"], f["here"], f["tick"])), f["command"])
                    self.assertEqual(mf.partitioned(f["cell"], f["tick"]), f["partitioned"])
                checked += 1
                hit += f["bid"][0] != "send" or f["command"][0] != "send"
        self.assertGreater(checked, 2000)
        self.assertGreater(hit, 100, "the vectors must exercise the faults, not only their absence")

    def test_chance_is_splitmix64_over_the_key(self):
        # Independent of the vectors: the first output of SplitMix64 from state 0 is known.
        self.assertEqual(faults._mix(0), 0xE220A8397B1DCDAF)
        c = [faults.chance(7, 0, 1, t) for t in range(1000)]
        self.assertTrue(all(0.0 <= x < 1.0 for x in c))

    def test_held_bids_come_out_when_due_in_order(self):
        held = faults.Held()
        bid = lambda r: Bid(r, 0, 0, 0, 1.0)
        held.hold(bid(1), 5)
        held.hold(bid(2), 3)
        held.hold(bid(3), 5)
        self.assertEqual(held.take_due(2), [])
        self.assertEqual([b.robot for b in held.take_due(3)], [2])
        self.assertEqual([b.robot for b in held.take_due(9)], [1, 3])


if __name__ == "__main__":
    unittest.main()
