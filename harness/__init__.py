"""vo-harness: fly a scripted trajectory over a synthetic terrain, render what an IMX477 camera sees,
feed the frames to the navigator under test, receive its output over MAVLink, score it, record it.

Conventions (frames, units, time) are in docs/conventions.md.
"""

__version__ = "0.1.0"
