"""gyreswarm-agent: a robot of a gyreswarm swarm written in Python.

It speaks the Rust robots' protocol over the same iceoryx2 services (`wire`, `link`,
`clock`, `cellbus`), plays the same message faults (`faults`) around its controller
(`side`), and runs the paper's auction controller (`auction`) with the Rust arithmetic in
the Rust order, so a swarm of Python and Rust robots gives the bits of an all-Rust one.
`python -m gyreswarm_agent --spec FILE --robot ID --world-pid PID` is one robot, as the
harness starts it.
"""

__version__ = "0.1.0"
