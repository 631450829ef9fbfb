"""The Python auction controller decides the Rust one's bits: every command (mode and u)
and every bid over long runs of random samples and bid sets (`vectors/auction.json`, from
`agent::Controller` by `agent/tests/python.rs`); and the schedule splits ticks as Rust's."""

import json
import math
import pathlib
import unittest

from gyreswarm_agent import auction, cellmap
from gyreswarm_agent.messages import Bid, Sample

VECTORS = pathlib.Path(__file__).parent / "vectors"


def bid(d):
    return Bid(d["robot"], d["cell"], d["tick"], d["round"], math.nan if d["distance"] is None else d["distance"])


class AuctionController(unittest.TestCase):
    def test_every_decision_is_the_rust_ones_bit_for_bit(self):
        v = json.loads((VECTORS / "auction.json").read_text())
        spec = v["spec"]
        m = cellmap.from_spec(spec)
        leaves = 0
        for run in v["runs"]:
            robot = run["robot"]
            c = auction.Auction(robot, spec["controller"], spec["control_dt"], m, spec["desired"])
            for step in run["steps"]:
                sample = Sample(robot, step["tick"], step["tick"] * spec["control_dt"], step["pos"], step["flow"])
                command, out = c.decide(sample, [bid(b) for b in step["bids"]])
                want = step["command"]
                with self.subTest(robot=robot, tick=step["tick"]):
                    self.assertEqual((command.mode, command.tick), (want["mode"], want["tick"]))
                    self.assertEqual([x.hex() for x in command.u], [float(x).hex() for x in want["u"]])
                    if step["bid"] is None:
                        self.assertIsNone(out)
                    else:
                        self.assertEqual(out, bid(step["bid"]))
                        self.assertEqual(out.distance.hex(), float(step["bid"]["distance"]).hex())
                leaves += want["mode"] == 3
        self.assertGreater(leaves, 50, "the vectors must make robots leave, not only stay")

    def test_the_schedule_rounds_as_rust_does(self):
        s = auction.Schedule(10.0, 8.0, 0.1)
        self.assertEqual((s.ticks_per_auction, s.active_ticks), (100, 80))
        self.assertEqual(s.split(250), (2, 50))
        self.assertTrue(s.is_auction(300) and not s.is_auction(301))
        self.assertEqual(auction.rust_round(2.5), 3)
        self.assertEqual(auction.rust_round(0.49999999999999994), 0)
        with self.assertRaises(auction.ScheduleError):
            auction.Schedule(0.1, 0.0, 0.1)


class Map(unittest.TestCase):
    def test_a_grid_locates_half_open_and_a_subset_leaves_the_rest_outside(self):
        m = cellmap.CellMap(4, 4, cellmap.Rect(0.0, 0.0, 80.0, 80.0))
        self.assertEqual(m.locate(0.0, 0.0), 0)
        self.assertEqual(m.locate(20.0, 0.0), 1)
        self.assertEqual(m.locate(80.0, 80.0), 15)
        self.assertIsNone(m.locate(80.1, 3.0))
        self.assertEqual(m.distance_to_boundary(25.0, 3.0, 1), 3.0)
        sub = cellmap.CellMap(4, 3, cellmap.Rect(0.0, 0.0, 4.0, 3.0), keep=[5, 6])
        self.assertEqual((sub.locate(1.5, 1.5), sub.locate(2.5, 1.5), sub.locate(0.5, 0.5)), (0, 1, None))


if __name__ == "__main__":
    unittest.main()
