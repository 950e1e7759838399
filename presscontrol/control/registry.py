"""The controller registry: every controller name in one place.

A registration (:class:`ControllerSpec`) says what a name is: the controller class, its gain record (the
default instance; its type is the record of the ``control.<name>`` section of the press configuration), a
one-line description, whether it is one of the paper's literal laws (no model terms beyond the paper), and
its force-capable variant (:mod:`presscontrol.control.force`) if it has one. Everything that lists
controllers reads it:

* ``make_controller`` / ``make_force_controller`` build by name (:meth:`ControllerSpec.make`);
* the ``control:`` section of the press configuration has one gain section per registered controller with a
  gain record, and ``control.default_controller`` accepts the registered names (:data:`NAMES`, a live view);
* the pipeline records the union of the registered controllers' diagnostics as columns
  (:func:`diagnostic_columns`, the classes' ``diag_names``), so that a controller's diagnostics cannot be
  forgotten;
* ``pressctl sim/run/compare/tune/robustness/latency --controller`` and pressd's configured controller are
  checked against it (:func:`get` / :func:`problems`: the field, the value, the registered names).

Adding a controller: a module with the :class:`~presscontrol.control.base.Controller` subclass (and its gain
record, declared with :func:`presscontrol.params.param`), and one :func:`register` line: the built-in
controllers are registered in :mod:`presscontrol.control` (``control/__init__.py``, so that importing any part
of the package registers them), others where they are defined (a test, a plugin). The class is built as ``cls(model, gains, name=name, terms=terms)``
unless the registration gives ``make``. A controller registered after the configuration records were built
(at import of :mod:`presscontrol.control.gains`: a test, a plugin imported later) runs with its declared
default gains; its ``control.<name>`` section exists only when it is registered before that.

Pure bookkeeping: no I/O, nothing per cycle (the pipeline resolves a name once, at set-up).
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Callable

from presscontrol.control.base import BASE_DIAG, NO_TERMS, Controller, model_terms
from presscontrol.errors import ConfigError


@dataclass(frozen=True)
class ControllerSpec:
    """One registered controller: ``cls`` the Controller subclass, ``gains`` its default gain record,
    ``force_cls`` its force-capable variant (a subclass with ``set_force``, :mod:`presscontrol.control.force`)."""

    name: str
    cls: Any
    gains: Any = None
    description: str = ""
    #: the config reference's line for ``control.<name>`` (default: the description)
    gains_doc: str = ""
    #: False: one of the paper's literal laws (no velocity-lag correction, valve lead or overlap)
    model_terms: bool = True
    force_cls: Any = None
    #: (spec, model, gains, control_params, period_s, terms) -> Controller; None: cls(model, gains, name=, terms=)
    make_fn: Callable | None = None
    #: (spec, model, gains, control_params, force_params) -> the force-capable controller
    make_force_fn: Callable | None = None

    @property
    def diag_names(self) -> tuple[str, ...]:
        """The diagnostics (recorded columns) of the position controller."""
        return tuple(self.cls.diag_names)

    @property
    def force_diag_names(self) -> tuple[str, ...]:
        return () if self.force_cls is None else tuple(self.force_cls.diag_names)

    def gains_in(self, control_params):
        """This controller's gain record in a ControlParams record (its declared default when the record has
        no section for it: registered after the records were built)."""
        g = getattr(control_params, self.name, None) if control_params is not None else None
        return self.gains if g is None else g

    def make(self, model, control_params, period_s: float = 1e-3) -> Controller:
        """A fresh controller for the HydraulicModel ``model`` with the gains of ``control_params`` (a
        ControlParams record) at the nominal period ``period_s``."""
        gains = self.gains_in(control_params)
        terms = model_terms(model, control_params, period_s) if self.model_terms else NO_TERMS
        if self.make_fn is not None:
            return self.make_fn(self, model, gains, control_params, period_s, terms)
        return self.cls(model, gains, name=self.name, terms=terms)

    def make_force(self, model, control_params, force_params) -> Controller:
        """The force-capable variant with the gains of ``control_params`` (None: the declared defaults) and
        the ForceParams ``force_params`` (ConfigError naming ``controller`` if there is no variant)."""
        if self.force_cls is None:
            raise ConfigError(problems([self.name], "controller", force=True))
        gains = self.gains_in(control_params)
        if self.make_force_fn is not None:
            return self.make_force_fn(self, model, gains, control_params, force_params)
        return self.force_cls(model, gains, name=self.name, force_params=force_params)


_REGISTRY: dict[str, ControllerSpec] = {}


def register(name: str, cls, gains=None, description: str = "", *, replace: bool = False, **kw) -> ControllerSpec:
    """Register controller ``name`` (see :class:`ControllerSpec` for the keywords). A name already registered
    raises ValueError unless ``replace``."""
    if not isinstance(name, str) or not name.isidentifier() or name != name.lower():
        raise ValueError(f"controller name {name!r}: a lower-case identifier (it is a config key and a CLI value)")
    if name in _REGISTRY and not replace:
        raise ValueError(f"controller {name!r} is already registered")
    for what, c in (("cls", cls), ("force_cls", kw.get("force_cls"))):
        if c is not None and not (isinstance(c, type) and issubclass(c, Controller)):
            raise TypeError(f"controller {name!r}: {what} must be a Controller subclass, not {c!r}")
        d = tuple(getattr(c, "diag_names", ())) if c is not None else BASE_DIAG
        if d[len(d) - len(BASE_DIAG):] != BASE_DIAG or len(set(d)) != len(d):
            raise ValueError(f"controller {name!r}: {what}.diag_names {d} must be distinct and end with {BASE_DIAG}")
    spec = ControllerSpec(name, cls, gains, description, **kw)
    _REGISTRY[name] = spec
    return spec


def unregister(name: str) -> None:
    """Remove a registration (tests that register their own controller clean up with this)."""
    _REGISTRY.pop(name, None)


def names(force: bool = False) -> tuple[str, ...]:
    """The registered names, in registration order (``force``: those with a force-capable variant)."""
    return tuple(n for n, s in _REGISTRY.items() if not force or s.force_cls is not None)


def specs() -> tuple[ControllerSpec, ...]:
    return tuple(_REGISTRY.values())


def expected(force: bool = False) -> str:
    """What a controller field expects, for error messages."""
    ns = names(force)
    return ("a controller with force control: " if force else "a registered controller: ") + "one of " + ", ".join(ns)


def problems(values, field: str = "--controller", force: bool = False, extra: tuple = ()) -> list:
    """(field, value, expected) for every value that is not a registered controller (nor one of ``extra``)."""
    ok = set(names(force)) | set(extra)
    out = []
    for v in values:
        if v not in ok:
            text = expected(force) + (", " + ", ".join(extra) if extra else "")
            close = difflib.get_close_matches(str(v), sorted(ok), n=1, cutoff=0.6)
            out.append((field, v, text + (f" (did you mean {close[0]!r}?)" if close else "")))
    return out


def get(name: str, field: str = "controller", force: bool = False) -> ControllerSpec:
    """The registration of ``name``; ConfigError naming ``field``, the value and the registered names."""
    spec = _REGISTRY.get(name) if isinstance(name, str) else None
    if spec is None or (force and spec.force_cls is None):
        raise ConfigError(problems([name], field, force))
    return spec


def diagnostic_columns(exclude=(), force: bool = False) -> tuple[str, ...]:
    """The union of every registered controller's diagnostics, in registration order (``force``: also those of
    the force-capable variants), without the names in ``exclude``."""
    out: list[str] = []
    for s in _REGISTRY.values():
        for n in s.diag_names + (s.force_diag_names if force else ()):
            if n not in out and n not in exclude:
                out.append(n)
    return tuple(out)


class _Names(Sequence):
    """The registered names as a live, read-only sequence (``in``, iteration, ``len``): a declaration made at
    import time (a config key's ``choices``) follows later registrations."""

    def __init__(self, force: bool = False):
        self._force = force

    def __getitem__(self, i):
        return names(self._force)[i]

    def __len__(self):
        return len(names(self._force))

    def __contains__(self, name):
        s = _REGISTRY.get(name) if isinstance(name, str) else None
        return s is not None and (not self._force or s.force_cls is not None)

    def __repr__(self):
        return repr(names(self._force))


#: every registered name / those with force control (live views)
NAMES = _Names()
FORCE_NAMES = _Names(force=True)


__all__ = ["ControllerSpec", "register", "unregister", "names", "specs", "get", "problems", "expected",
           "diagnostic_columns", "NAMES", "FORCE_NAMES"]
