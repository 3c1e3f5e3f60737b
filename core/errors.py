"""The add-on's one domain error type.

Every error a user can cause or fix (a bad file, a path that cannot be followed, a rig
that does not fit, a missing network) is a MotionMatchingError with a message that says
what is wrong and how to fix it. Operators catch this type alone and report its message;
anything else is a bug and is allowed to surface.
"""


class MotionMatchingError(ValueError):
    """A problem with the user's data or settings; str(error) is the message for the user."""


# What the long operators (import, build, bake, train) stop on and report as a clean
# failure: the domain error, and a Ctrl-C that a headless run (tools/batch_bake.py) raises
# inside them. A Ctrl-C is KeyboardInterrupt, not a MotionMatchingError: that is a
# ValueError, and a parser's `except ValueError` would swallow it and lose the Ctrl-C.
STOPS = (MotionMatchingError, KeyboardInterrupt)
