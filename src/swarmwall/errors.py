"""Every error swarmwall raises on purpose, under one base class.

The command line turns any :class:`SwarmwallError` into one line ``error: <message>`` and exit
code 2 (``commands.common.guarded``); anything else is a bug and keeps its traceback. Errors about
values also derive from ``ValueError`` so that library callers catching that keep working.
"""

from __future__ import annotations


class SwarmwallError(Exception):
    """A problem with the user's input or environment, phrased as one line."""


class UserError(SwarmwallError):
    """Bad input or environment that has no more specific class (a missing extra, an unwritable
    directory, a bad command-line option)."""


class ConfigError(SwarmwallError, ValueError):
    """A configuration problem (file, key or value)."""


class LayoutError(SwarmwallError, ValueError):
    """An unknown layout, or a layout that cannot fit its robots."""


class ControllerError(SwarmwallError, ValueError):
    """A controller that cannot be used: a broken plug-in, or two controllers of one name."""


class UnknownControllerError(SwarmwallError, ValueError):
    """A controller name that is not registered."""


class MetricError(SwarmwallError, ValueError):
    """A metric that cannot be used: unknown, a broken plug-in, or two metrics of one name."""


class StateCodeError(ControllerError):
    """A controller's decision returned a state code outside 0 .. len(states) - 1."""


class CheckpointError(UserError):
    """A checkpoint or policy file that cannot be used (missing, damaged, foreign, unsafe)."""


class ExperimentError(SwarmwallError):
    """An experiment that cannot run or be read (foreign output directory, missing results, ...)."""


class VideoError(SwarmwallError, ValueError):
    """A bad render request (unknown extension, bad sizes)."""


class RecordError(ExperimentError, ValueError):
    """A file read back (manifest, chunk meta, plan, seed manifest) that is not what swarmwall wrote:
    missing keys, wrong types, out-of-range values, not JSON."""
