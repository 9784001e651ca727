"""The arm's contacts of every run (rrc.scenes.contacts, run_reach's ``arm_contacts``)."""

import numpy as np
import pytest

import rrc.loop.closed_loop as closed_loop
from rrc.control.factory import make_controller
from rrc.law.task import Target
from rrc.loop.closed_loop import ReachSettings, run_reach
from rrc.loop.metrics import summarize
from rrc.models import load_robot
from rrc.scenes.contacts import NO_CONTACTS, ArmContacts, ContactCounter
from rrc.scenes.simulation import Simulation

#: Issue 13, case 7: from the Panda's home the hand hits its own link 2 on the way (without
#: the guarded law's collision dampers, which keep it off: tests/test_plan_reach.py).
SELF_HIT = np.array([-0.4908924466761853, 0.23516167097555618, 0.2498891613019288])


class _Live:
    """A controller that reads the simulation's own contacts before every solve."""

    def __init__(self, controller, simulation):
        self.controller, self.simulation, self.flags = controller, simulation, []
        self.name, self.robot, self.limits = controller.name, controller.robot, controller.limits
        self.params, self.mask = controller.params, controller.mask

    def solve(self, q, target, qdot_prev):
        self.flags.append(bool(self.simulation.arm_contacts()))
        return self.controller.solve(q, target, qdot_prev)


def test_the_runs_contacts_are_the_simulations_own_at_every_step():
    robot = load_robot("panda")
    simulation = Simulation(robot)
    live = _Live(make_controller("guarded", robot, "position", collision=False), simulation)
    run = run_reach(live, Target(SELF_HIT), None, ReachSettings(duration=6.0), simulation)
    live.flags.append(bool(simulation.arm_contacts()))  # the state after the last step
    contacts = run.arm_contacts
    assert not live.flags[0] and not contacts.at_start
    after_steps = live.flags[1:]
    assert contacts.steps == sum(after_steps) > 100
    assert contacts.first_step == after_steps.index(True)
    assert ("robot/panda_leftfinger", "robot/panda_link2") in contacts.pairs
    assert contacts.deepest > 0.0
    summary = summarize(run)
    assert summary["arm_contact_steps"] == contacts.steps
    assert summary["first_arm_contact_s"] == pytest.approx((contacts.first_step + 1) * run.dt)
    assert ["robot/panda_leftfinger", "robot/panda_link2"] in summary["arm_contact_pairs"]
    assert summary["max_arm_penetration_m"] == contacts.deepest


def test_a_run_without_contact_replays_nothing(monkeypatch):
    def refuse(*args):
        raise AssertionError("replayed a run that had no contact")

    monkeypatch.setattr(closed_loop, "ContactCounter", refuse)
    robot = load_robot("ur5")
    run = run_reach(make_controller("guarded", robot, "position"), Target(robot.demo_target))
    assert run.reached and run.arm_contacts == NO_CONTACTS
    summary = summarize(run)
    assert summary["arm_contact_steps"] == 0 and summary["first_arm_contact_s"] is None
    assert summary["arm_contact_pairs"] == [] and not summary["arm_contact_at_start"]


def test_a_start_in_the_table_is_counted_and_named():
    robot = load_robot("ur5")
    q = np.array(robot.home)
    q[1] = -0.97  # leans the arm forward into the table
    counter = ContactCounter(Simulation(robot))
    assert not counter.touching(robot.home) and counter.touching(q)
    pairs, depth = counter.contacts_at(q)
    assert pairs and all(pair[0] == "table" for pair in pairs) and depth > 0.0
    run = run_reach(make_controller("guarded", robot, "position"), Target(robot.demo_target),
                    q, ReachSettings(duration=0.2))
    assert run.arm_contacts.at_start and summarize(run)["first_arm_contact_s"] == 0.0


def test_joined_contacts_shift_the_first_step_and_merge_the_pairs():
    first = ArmContacts(0, False, None, (), 0.0)
    second = ArmContacts(3, True, 5, (("table", "robot/a"),), 0.002)
    third = ArmContacts(1, False, 0, (("robot/b", "robot/c"), ("table", "robot/a")), 0.001)
    joined = ArmContacts.joined([first, second, third], [0, 100, 250])
    assert joined == ArmContacts(4, False, 105, (("robot/b", "robot/c"), ("table", "robot/a")),
                                 0.002)
    assert ArmContacts.joined([], []) == NO_CONTACTS


def test_rrc_reach_says_when_the_arm_touched_something(capsys):
    from rrc.cli import main

    main(["reach", "--robot", "panda", "--target", *map(str, SELF_HIT), "--controller", "dls"])
    out = capsys.readouterr().out
    assert "arm contact: " in out and "robot/panda_leftfinger / robot/panda_link2" in out
    main(["reach", "--robot", "panda", "--target", *map(str, SELF_HIT)])  # the dampers
    assert "arm contact" not in capsys.readouterr().out
    main(["reach", "--robot", "panda"])
    assert "arm contact" not in capsys.readouterr().out
