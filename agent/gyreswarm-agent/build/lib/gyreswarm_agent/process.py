"""One robot process: its controller, side, link and cell bus built from the agent spec,
then its loop (`agent/src/process.rs`)."""

from . import auction, cellmap, faults, robot
from .profile import Profile
from .cellbus import CellBus
from .link import RobotLink
from .side import RobotSide


def barrier(spec):
    """The ticks on which this robot meets the world's barrier: the run's auction schedule
    when the run holds auctions (`auctions`), whatever this robot's own policy."""
    if not spec.get("auctions", False):
        return None
    c = spec["controller"]
    return auction.Schedule(c["T_a"], c["T_c"], spec["control_dt"])


def run_robot(spec, robot_id, world, stopping):
    """Run robot `robot_id` of the run `spec` describes until the world stops it; "stopped"
    or "signalled"."""
    m = cellmap.from_spec(spec)
    controller = auction.make_controller(robot_id, spec, m)
    side = RobotSide(robot_id, controller, m, barrier(spec), faults.MessageFaults(spec.get("message_faults")))
    link = RobotLink(spec, robot_id)
    bus = CellBus(link.node, link.cfg, spec["robots"], robot_id)
    patience = max(spec.get("patience_ms", 500), 1) / 1000.0
    set_wait = spec.get("set_wait_ms", 2500) / 1000.0
    profile = Profile() if spec.get("profile") else None
    end = robot.run(side, link, m, bus, patience, set_wait, stopping, world.alive, profile)
    if end == robot.STOPPED and profile is not None:
        profile.leave(spec, robot_id)
    return end
