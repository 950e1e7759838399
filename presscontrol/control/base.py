"""The one small interface every controller implements (EDO, ARC, PID).

A controller is a pure function of numbers with state: no I/O, no clock, no logging, no allocation in
``update``. Its contract, enforced here once for all of them:

* ``reset(x1, x2, p1, p2, x1d, v1d, a1d, j1d, u0=0.0)`` starts the states from the measurement (and the
  reference at that instant) so that enabling or switching does not jump the command (bumpless). ``u0`` is
  the command in force at that instant (0 V at enable, the previous controller's command at a switch); it is
  in ``self.last_u`` when ``_reset`` runs, for controllers that preset an integral state to meet it.
* ``update(x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt) -> u_v``: x1 [m], x2 [m/s] (estimated velocity), p1, p2 [Pa],
  the reference and its derivatives up to jerk [m, m/s, m/s^2, m/s^3], the measured period dt [s]. Returns the
  valve command in V, saturated to +-u_max, always finite:
  - a NaN/inf in any input, or dt <= 0, returns 0.0 without touching the states and sets ``input_fault`` = 1;
  - a non-finite result of the law (an internal blow-up) returns 0.0 and sets ``input_fault`` = 2 (the
    controller must then be reset);
  - ``sat`` is +1/-1 when the command was clipped at +u_max/-u_max, else 0.
* ``diag`` is a list of floats updated in place, named by ``diag_names`` (unit-suffixed), whose last two are
  always ``sat`` and ``input_fault``.

Subclasses call ``super().__init__(model, name)`` (``model`` is a
:class:`~presscontrol.hydraulics.HydraulicModel`), implement ``_reset(...)`` and ``_law(...) -> u``
(unsaturated, may be anything) and declare ``diag_names`` ending with ``BASE_DIAG``. They may read ``self.last_u`` (the saturated command returned by the
previous update, 0 after reset) for anti-windup, and ``self.u_max``.
"""

from __future__ import annotations

from typing import NamedTuple

BASE_DIAG = ("sat", "input_fault")


class ModelTerms(NamedTuple):
    """The terms beyond the paper that every model-based controller (edo, arc, pid_ff's feed-forward) takes
    from the press's declarations, one definition for all (``control.velocity_lag_correction``,
    ``valve_lead``, ``overlap_compensation``; :func:`model_terms`):

    * ``tau_v`` [s]: the velocity estimate's own lag (its design, estimators.group_delay_s); the law uses
      x2 + tau_v a1d;
    * ``tau_ff`` [s]: the valve data sheet's lag 2 zeta/w_n plus half a sample (the hold): the feed-forward
      part of the command is led by it;
    * ``overlap_v`` [V], ``overlap_switch_mps`` [m/s]: the data sheet's spool overlap, added as
      overlap tanh(v1d/overlap_switch_mps) in the direction of the reference velocity.
    """

    tau_v: float = 0.0
    tau_ff: float = 0.0
    overlap_v: float = 0.0
    overlap_switch_mps: float = 1.0


#: none of them (the paper's literal laws)
NO_TERMS = ModelTerms()


def model_terms(model, control_params, period_s: float) -> ModelTerms:
    """The ModelTerms of ``control_params`` (a ControlParams record) for ``model`` at the nominal period."""
    from presscontrol.control.estimators import group_delay_s

    cp = control_params
    return ModelTerms(group_delay_s(cp.velocity_filter_hz, period_s) if cp.velocity_lag_correction else 0.0,
                      (model.valve_lag_s + 0.5 * period_s) if cp.valve_lead else 0.0,
                      model.overlap_v if cp.overlap_compensation else 0.0,
                      cp.overlap_switch_mps)


class Controller:
    """Base class: the finite-input check, saturation and the common diagnostics."""

    NAME = "base"  # the default ``name``; make_controller passes the registry name (e.g. edo_paper)
    diag_names: tuple[str, ...] = BASE_DIAG

    __slots__ = ("name", "model", "u_max", "diag", "last_u", "_i_sat", "_i_fault")

    def __init__(self, model, name: str | None = None):
        self.name = name or self.NAME
        self.model = model
        self.u_max = float(model.u_max)
        self.diag = [0.0] * len(self.diag_names)
        n = len(self.diag_names)
        assert self.diag_names[n - 2:] == BASE_DIAG, "diag_names must end with ('sat', 'input_fault')"
        self._i_sat = n - 2
        self._i_fault = n - 1
        self.last_u = 0.0

    # ---- the contract
    def reset(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d, u0: float = 0.0) -> None:
        """Start every state from the measurement (bumpless). Non-finite inputs are replaced by safe values
        (0 velocity, the reference position) so that the states stay finite; ``input_fault`` reports it."""
        fault = 0.0
        s = x1 + x2 + p1 + p2 + x1d + v1d + a1d + j1d
        if s - s != 0.0:
            fault = 1.0
            x1d, v1d, a1d, j1d = _fin(x1d, 0.0), _fin(v1d, 0.0), _fin(a1d, 0.0), _fin(j1d, 0.0)
            x1 = _fin(x1, x1d)
            x2 = _fin(x2, 0.0)
            p1 = _fin(p1, 0.0)
            p2 = _fin(p2, 0.0)
        diag = self.diag
        for i in range(len(diag)):
            diag[i] = 0.0
        self.last_u = u0 if u0 - u0 == 0.0 else 0.0
        self._reset(x1, x2, p1, p2, x1d, v1d, a1d, j1d)
        diag[self._i_fault] = fault

    def update(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt) -> float:
        """One sample of the law; see the module docstring for the contract."""
        s = x1 + x2 + p1 + p2 + x1d + v1d + a1d + j1d + dt
        if s - s != 0.0 or not dt > 0.0:  # NaN or inf somewhere (inf - inf and NaN are never 0)
            self.diag[self._i_fault] = 1.0
            self.diag[self._i_sat] = 0.0
            self.last_u = 0.0
            return 0.0
        u = self._law(x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt)
        diag = self.diag
        if u - u != 0.0:
            diag[self._i_fault] = 2.0
            diag[self._i_sat] = 0.0
            self.last_u = 0.0
            return 0.0
        diag[self._i_fault] = 0.0
        um = self.u_max
        if u > um:
            u = um
            diag[self._i_sat] = 1.0
        elif u < -um:
            u = -um
            diag[self._i_sat] = -1.0
        else:
            diag[self._i_sat] = 0.0
        self.last_u = u
        return u

    def gap(self) -> None:
        """The pipeline's stall policy: the next sample follows a gap (a stall) much longer than the period
        it is integrated with. States integrated with dt are already protected by the clamped dt; a
        controller whose estimates difference measurements over the interval (the EDO's flow estimate)
        re-anchors them here instead of learning from the gap. Default: nothing."""

    # ---- what a controller implements
    def _reset(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _law(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def diagnostics(self) -> dict[str, float]:
        """The diagnostics as a name -> value mapping (not for the cycle: it allocates)."""
        return dict(zip(self.diag_names, self.diag))


def _fin(v, default):
    return v if v - v == 0.0 else default


__all__ = ["Controller", "BASE_DIAG", "ModelTerms", "NO_TERMS", "model_terms"]
