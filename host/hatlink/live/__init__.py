"""Live views of a running session: one state object, a terminal view, a web view.

:class:`LiveState` (``hatlink.live.state``) is the snapshot every view reads;
:class:`LiveStateObserver` keeps the newest one of a
:class:`~hatlink.session.Session`, built from the objects the session and
the safety gate produce, so no view can disagree with what the robot is told.
See docs/live-view.md.
"""

from . import state
from .state import *  # noqa: F403 - the package's names are the state module's

__all__ = list(state.__all__)
