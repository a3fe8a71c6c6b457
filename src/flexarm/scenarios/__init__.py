"""Every experiment, defined once: the CLI, the notebooks, the tests and the benchmarks use these.

A scenario is a function returning a :class:`Scenario` (plant, controller, reference and the
settings of :func:`flexarm.simulate`). Register one with :func:`scenario`; list them with
:func:`names`; run one with :func:`run`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from flexarm.errors import UnknownNameError


@dataclass
class Scenario:
    """What :func:`flexarm.simulate` needs, plus what the thesis claims about it."""

    name: str
    plant: object
    controller: object
    reference: object
    settings: dict = field(default_factory=dict)
    description: str = ""
    thesis: str = ""

    def run(self, **overrides):
        """Simulate this scenario; keyword overrides replace its settings (see :func:`flexarm.simulate`)."""
        from flexarm.sim import simulate

        return simulate(self.plant, self.controller, self.reference, **{**self.settings, **overrides})


_REGISTRY: dict[str, tuple[Callable[[], Scenario], str]] = {}


def scenario(name: str, summary: str):
    """Decorator registering a scenario factory under ``name``."""

    def register(fn):
        _REGISTRY[name] = (fn, summary)
        return fn

    return register


def names() -> dict[str, str]:
    """name -> one-line summary of every registered scenario."""
    return {k: v[1] for k, v in _REGISTRY.items()}


def get(name: str) -> Scenario:
    """Build a fresh scenario (new controller, new plant) by name."""
    try:
        fn = _REGISTRY[name][0]
    except KeyError:
        import difflib

        close = difflib.get_close_matches(name, list(_REGISTRY), n=3, cutoff=0.4)
        raise UnknownNameError(f"unknown scenario {name!r}" + (f"; did you mean {close}?" if close else "")
                               + f" Scenarios: {', '.join(_REGISTRY)}") from None
    return fn()


def run(name: str, **overrides):
    """Build and simulate scenario ``name``; keyword overrides go to :func:`flexarm.simulate`."""
    return get(name).run(**overrides)


# ---------------------------------------------------------------------------- definitions
from flexarm.scenarios import baselines, ch3, ch4, ch5, ch6  # noqa: E402,F401  (registers their scenarios)

__all__ = ["Scenario", "get", "names", "run", "scenario"]
