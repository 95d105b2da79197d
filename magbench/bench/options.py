"""How a run is run, passed explicitly from the command line down to the trials.

The data directory, debug output, the plug-in search path and the stop request were process
state (an environment variable set by --data-dir, MAGBENCH_DEBUG read in the trial, a cwd
appended to sys.path, a module-level event); a `RunOptions` carries them instead, so two runs in
one process with different options do not see each other's.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass, field
from pathlib import Path

from ..io.recordings import data_dir as env_data_dir
from ..models import kernels

DEBUG_ENV = "MAGBENCH_DEBUG"


@dataclass(frozen=True)
class RunOptions:
    """data_dir: the folder of the real recordings that scenarios name (None: none given);
    debug: print the traceback of an estimator that raises (its row still says what happened);
    plugin_path: folders searched, after the installed packages, for a plug-in 'package.module:Class'
    (None: the current directory, as `python -m` would); stop: set it (e.g. from a SIGINT handler)
    to stop the run after the trial in progress. A worker process gets a copy with a fresh stop:
    the parent decides when to stop."""

    data_dir: Path | None = None
    debug: bool = False
    plugin_path: tuple[Path, ...] | None = None
    stop: threading.Event = field(default_factory=threading.Event, compare=False, repr=False)

    @classmethod
    def from_env(cls, **given) -> RunOptions:
        """The documented defaults: data_dir from MAGBENCH_DATA, debug from MAGBENCH_DEBUG (read here,
        once, at the top of a run); keywords given (not None) win. $MAGBENCH_KERNEL is checked here
        too: a bad value is one error, not a failed trial per fit."""
        kernels.choice()
        defaults = {"data_dir": env_data_dir(), "debug": bool(os.environ.get(DEBUG_ENV))}
        return cls(**{**defaults, **{k: v for k, v in given.items() if v is not None}})

    def request_stop(self, *_args) -> None:
        """Ask the run to stop after the trial in progress (a SIGINT handler).

        Raising KeyboardInterrupt inside a solve would not do: IPOPT catches it and returns a failed
        solve, which would be recorded as a failed trial.
        """
        self.stop.set()

    def __reduce__(self):
        return RunOptions, (self.data_dir, self.debug, self.plugin_path)
