"""Discrete closed loop: controller protocol, PI controller, runner, recording, rate references.

The loop talks to a table source (:mod:`ratetable.source`), never to the
FMU.  See docs/closed_loop.md and docs/architecture.md.
"""

from ratetable.loop.controllers import ConstantVoltage, PIRateController
from ratetable.loop.protocol import Controller
from ratetable.loop.recorder import Recording
from ratetable.loop.runner import LoopRunner
from ratetable.loop.setpoint import ProfileReference, Segment, SegmentSchedule

__all__ = ["Controller", "PIRateController", "ConstantVoltage", "LoopRunner", "Recording",
           "Segment", "SegmentSchedule", "ProfileReference"]
