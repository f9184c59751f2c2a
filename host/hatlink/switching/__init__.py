"""Switch inputs: what the user decides (start, stop, a mode), behind one small interface.

:class:`Operator` is the seam between a session and whatever chooses modes:
a speech recogniser after a head shake, a clicker, a head gesture, a
script, or a recording.  Today's implementations are in
:mod:`hatlink.switching.operators`: :class:`ScriptedOperator` (a scripted
session stands in for speech), :class:`RecordedOperator` (decisions stored
in a capture) and :class:`CyclingOperator` (each shake selects the next
mode), in :mod:`hatlink.switching.clicker`: :class:`ClickerOperator`
(a clicker, a key or the hat's switch: single/double/triple/hold), and in
:mod:`hatlink.switching.gesture`: :class:`GestureOperator` (head shakes
alone: a large one starts or pauses, a small one steps the mode).  Those two
decide by the robot's state, read through the :class:`RobotView` the session
attaches.
"""

from .clicker import ClickerOperator, ClickInterpreter
from .gesture import GestureOperator
from .operators import ACTIONS, Action, CyclingOperator, Operator, RecordedOperator, RobotView, ScriptedOperator

__all__ = [
    "ACTIONS",
    "Action",
    "ClickInterpreter",
    "ClickerOperator",
    "CyclingOperator",
    "GestureOperator",
    "Operator",
    "RecordedOperator",
    "RobotView",
    "ScriptedOperator",
]
