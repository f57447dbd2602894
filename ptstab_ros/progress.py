# SPDX-License-Identifier: Apache-2.0
"""
Progress of a long design: its phase and the fraction of phases done, after a threshold.

A design names each phase as it starts (ptstab_ros.core.design.Design._enter, which calls
``ptstab_ros.core.design.progress_hook``). :class:`DesignProgress` installs itself as that hook
for the duration of a ``with`` block and reports, through any one-line sink (``print`` to
stderr for the CLI, a ROS logger's ``info`` for the controller node):

- nothing while the block has run less than ``threshold`` s (a quick design stays silent);
- then the current phase, as ``design phase 3/5: delta_c (...) (2.1 s)``;
- every later phase as it starts, and the current one again every ``period`` s.

The controller node wires it as::

    from ptstab_ros.progress import DesignProgress
    with DesignProgress(self.get_logger().info):
        design, cert = certified_from_params(params)
"""
from __future__ import annotations

import importlib
import os
import sys
import threading
import time
from typing import Callable

# The module, not the API's function ptstab_ros.core.design of the same name.
design_module = importlib.import_module('.core.design', __package__)

__all__ = ['DesignProgress', 'PHASES', 'THRESHOLD_S', 'PERIOD_S', 'THRESHOLD_ENV',
           'stderr_sink', 'threshold_from_env']

# A design quicker than this says nothing.
THRESHOLD_S = 1.5
# The current phase is repeated this often while it lasts.
PERIOD_S = 5.0
# `ptstab` reads its threshold from this variable (s), e.g. 0 to see every phase.
THRESHOLD_ENV = 'PTSTAB_PROGRESS_AFTER'
# The phases of a design in order, by the start of the name the design gives each
# (Design._build, LawDesign.certify); the fraction is the phase's position among them.
PHASES = ('the frames', 'gamma0', 'delta_', 'T_f', 'the run-stage table')


def threshold_from_env(default: float = THRESHOLD_S) -> float:
    """Return the threshold of THRESHOLD_ENV (s), else `default`; a bad value is ignored."""
    try:
        value = float(os.environ.get(THRESHOLD_ENV, default))
    except ValueError:
        return default
    return value if value >= 0 else default


def stderr_sink(prefix: str) -> Callable[[str], None]:
    """Return a sink that prints `prefix`: text as one line on stderr."""
    def emit(text: str) -> None:
        print(f'{prefix}: {text}', file=sys.stderr, flush=True)
    return emit


class DesignProgress:
    """
    Report the phases of the designs made inside a ``with`` block (see the module docstring).

    Parameters
    ----------
    emit : callable
        Takes one line of text.
    threshold : float
        Seconds of silence before the first line.
    period : float
        Seconds between repeats of a phase that lasts.
    enabled : bool
        False: nothing is printed (``--quiet``); ``phase`` is still tracked (for the
        message of an interrupted design).

    """

    def __init__(self, emit: Callable[[str], None], threshold: float = THRESHOLD_S,
                 period: float = PERIOD_S, enabled: bool = True) -> None:
        self.emit = emit
        self.threshold = float(threshold)
        self.period = float(period)
        self.enabled = enabled
        self.phase = ''
        self._start = 0.0
        self._speaking = False
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._thread: threading.Thread | None = None
        self._previous: Callable[[str], None] | None = None

    def line(self) -> str:
        """Return the text of the current phase: 'design phase k/N: <name> (<elapsed> s)'."""
        k = next((i + 1 for i, name in enumerate(PHASES) if self.phase.startswith(name)), None)
        where = f'design phase {k}/{len(PHASES)}' if k else 'design'
        return f'{where}: {self.phase} ({time.monotonic() - self._start:.1f} s)'

    def __call__(self, step: str) -> None:
        """Take the name of the phase that starts (the design's hook)."""
        if self._previous is not None:
            self._previous(step)
        with self._lock:
            self.phase = step
            if self._speaking:
                self.emit(self.line())

    def _watch(self) -> None:
        if self._done.wait(self.threshold):
            return
        while True:
            with self._lock:
                self._speaking = True
                if self.phase:
                    self.emit(self.line())
            if self._done.wait(self.period):
                return

    def __enter__(self) -> 'DesignProgress':
        self._start = time.monotonic()
        self._previous = design_module.progress_hook
        design_module.progress_hook = self
        if self.enabled:
            self._thread = threading.Thread(target=self._watch, name='design-progress',
                                            daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        design_module.progress_hook = self._previous
        self._done.set()
        if self._thread is not None:
            self._thread.join()
