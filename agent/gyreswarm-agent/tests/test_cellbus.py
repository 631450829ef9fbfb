"""The Python cell bus on a namespace of the test's own: a member claims the auctioneer role,
and bids under another robot's id, for another cell, or with a non-finite distance are
dropped where they arrive, as the Rust auctioneer drops them."""

import glob
import math
import os
import shutil
import time
import unittest

from gyreswarm_agent import link
from gyreswarm_agent.cellbus import CellBus
from gyreswarm_agent.wire import WireBid


def bid(robot, rnd, cell=0, distance=None):
    return WireBid(tick=rnd * 10, sent_ns=0, robot=robot, cell=cell, round=rnd, distance=float(robot) if distance is None else distance)


class CellBusTest(unittest.TestCase):
    def setUp(self):
        self.ns = f"pytest{os.getpid()}x{int(time.monotonic_ns() % 1_000_000)}"
        os.makedirs(f"/dev/shm/{self.ns}", exist_ok=True)
        self.cfg = link.config(self.ns, "/dev/shm")
        self.members = []

    def tearDown(self):
        for m in self.members:
            m.close()
        self.members = []
        self.nodes = None
        shutil.rmtree(f"/dev/shm/{self.ns}", ignore_errors=True)
        for path in glob.glob(f"/dev/shm/{self.ns}_*"):
            os.remove(path)

    def member(self, robot, cell=0):
        node = link.node(self.cfg, f"robot-{robot}")
        bus = CellBus(node, self.cfg, 8, robot)
        m = bus.join(cell)
        self.members.append(m)
        return bus, m

    def test_one_member_claims_the_role_and_lying_bids_are_dropped_where_they_arrive(self):
        bus0, auctioneer = self.member(0)
        self.assertTrue(bus0.claim(auctioneer))
        bus1, honest = self.member(1)
        self.assertFalse(bus1.claim(honest), "the role is taken")
        bus2, liar = self.member(2)
        bus2.claim(liar)
        self.assertEqual(auctioneer.publish(bid(0, 4)), 1)
        self.assertEqual(honest.publish(bid(1, 4)), 1)
        liar.publish(bid(5, 4))  # under robot 5's id
        liar.publish(bid(2, 4, cell=3))  # for another cell
        liar.publish(bid(2, 4, distance=math.nan))  # not finite
        got, bids = auctioneer.round_set(4, time.monotonic())
        self.assertTrue(got)
        self.assertEqual([(b.robot, b.round) for b in bids], [(0, 4), (1, 4)], "only the honest bids count")
        # A member receives the set the auctioneer published.
        got, seen = honest.round_set(4, time.monotonic() + 5)
        self.assertTrue(got)
        self.assertEqual([b.robot for b in seen], [0, 1])
        liar.publish(bid(2, 5))
        got, bids = auctioneer.round_set(5, time.monotonic())
        self.assertEqual([b.robot for b in bids], [2], "the liar's honest bid counts")


if __name__ == "__main__":
    unittest.main()
