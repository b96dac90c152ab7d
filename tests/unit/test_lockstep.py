"""The lockstep handshake helpers with dummy publishers: matching ticks, late and early answers, timeouts."""

import dataclasses
import threading

import numpy as np
import pytest

from rov_hil.contract.messages import SimClock, ThrusterCommand
from rov_hil.runtime.lockstep import LockstepFollower, LockstepLeader, LockstepTimeout
from rov_hil.runtime.mailbox import Mailbox, simulator_channels, vehicle_channels


class LoopbackPublisher:
    """Stands in for a ContractPublisher: 'publishes' by handing the bytes to a mailbox."""

    def __init__(self, mailbox, channel, payload_type):
        self.mailbox, self.channel, self.payload_type = mailbox, channel, payload_type
        self.key = "rov/test/sim/clock"
        self.sent = []
        self.matched = True

    def put(self, payload, *, t_publish, seq=None):
        p = dataclasses.replace(payload, seq=seq, t_publish=t_publish)
        self.sent.append(p)
        self.mailbox.offer(self.channel, p.encode())
        return p

    def wait_matched(self, timeout):
        return self.matched


def command(seq, t):
    return ThrusterCommand(seq=seq, t_sample=t, armed=1, force=np.full(8, float(seq))).encode()


def test_ticks_from_the_simulator_become_loop_ticks():
    control = Mailbox(vehicle_channels("v", clock=True))
    leader_pub = LoopbackPublisher(control, "clock", SimClock)
    sims = Mailbox(simulator_channels("v"))
    leader = LockstepLeader(leader_pub, sims, timeout=0.05)
    follower = LockstepFollower(control, 0.01, timeout=0.05)
    for k in range(3):
        leader.publish_tick(k, k * 0.01)
    ticks = [follower.wait() for _ in range(3)]
    assert [(t.index, t.t, t.dt) for t in ticks] == [(0, 0.0, 0.01), (1, 0.01, 0.01), (2, 0.02, 0.01)]
    assert follower.command_seq() == 2 and follower.gaps == 0
    assert [p.seq for p in leader_pub.sent] == [0, 1, 2]  # the clock's seq is the tick
    leader.publish_tick(5, 0.05)
    assert follower.wait().index == 5 and follower.gaps == 1
    with pytest.raises(LockstepTimeout, match="after tick 5"):
        follower.wait()


def test_leader_takes_the_matching_command_drops_late_and_keeps_early_ones():
    sims = Mailbox(simulator_channels("v"))
    leader = LockstepLeader(LoopbackPublisher(Mailbox(vehicle_channels("v", clock=True)), "clock", SimClock),
                            sims, timeout=0.05)
    sims.offer("command", command(3, 0.03))  # answers a tick already done
    sims.offer("command", command(5, 0.05))
    sims.offer("command", command(6, 0.06))  # answers a tick not published yet
    got = leader.wait_command(5)
    assert got.seq == 5 and leader.late_commands == 1
    assert leader.wait_command(6).seq == 6  # kept, no wait
    with pytest.raises(LockstepTimeout, match="tick 7"):
        leader.wait_command(7)


def test_leader_waits_for_an_answer_from_another_thread():
    sims = Mailbox(simulator_channels("v"))
    leader = LockstepLeader(LoopbackPublisher(Mailbox(vehicle_channels("v", clock=True)), "clock", SimClock),
                            sims, timeout=2.0)
    timer = threading.Timer(0.05, lambda: sims.offer("command", command(0, 0.0)))
    timer.start()
    try:
        assert leader.wait_command(0).force[0] == 0.0
    finally:
        timer.join()


def test_wait_ready_and_wiring_checks():
    sims = Mailbox(simulator_channels("v"))
    pub = LoopbackPublisher(Mailbox(vehicle_channels("v", clock=True)), "clock", SimClock)
    pub.matched = False
    with pytest.raises(LockstepTimeout, match="no subscriber"):
        LockstepLeader(pub, sims).wait_ready(0.01)
    with pytest.raises(ValueError, match="SimClock channel"):
        LockstepFollower(Mailbox(vehicle_channels("v")), 0.01)
    with pytest.raises(ValueError, match="ThrusterCommand channel"):
        LockstepLeader(pub, Mailbox(vehicle_channels("v")))


def test_follower_waits_for_the_tick_sample_of_another_publisher():
    """With the clock from the driver node, tick k is returned only once the simulator's sim/truth of
    t_k is in the mailbox too; a tick whose truth is late stays queued, not lost."""
    from rov_hil.contract.messages import SimTruth

    control = Mailbox(vehicle_channels("v", clock=True, truth=True))
    clock = LoopbackPublisher(control, "clock", SimClock)
    follower = LockstepFollower(control, 0.01, timeout=0.05, after="truth")
    clock.put(SimClock(t_sample=0.0, tick=0), t_publish=0.0, seq=0)
    with pytest.raises(LockstepTimeout, match="no truth sample of tick 0"):
        follower.wait()
    control.offer("truth", SimTruth(seq=0, t_sample=0.0, t_publish=0.0).encode())
    assert follower.wait().index == 0
    control.offer("truth", SimTruth(seq=1, t_sample=0.01, t_publish=0.01).encode())  # before its clock: fine
    clock.put(SimClock(t_sample=0.01, tick=1), t_publish=0.01, seq=1)
    assert follower.wait().index == 1
    with pytest.raises(ValueError, match="no channel"):
        LockstepFollower(Mailbox(vehicle_channels("v", clock=True)), 0.01, after="truth")
