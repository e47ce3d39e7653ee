"""``damper_node``: the rclpy adapter around the model core.

Subscribes ``displacement`` (std_msgs/Float64, u_m in m); on a timer at
``publish_rate`` advances the model by the elapsed time in steps of ``dt`` and
publishes ``force`` (F_d of (2.9), N; positive while extending, i.e. the sign
of the velocity: a resistance), ``energy/upper`` and ``energy/lower`` (E of
(3.5), J); ``/diagnostics`` about once a second; service ``~/reset``.

All names are relative, so ``-r __ns:=/rig/front_left`` and remaps work.
No physics here: the step, the force and the ledger are in :mod:`damper_ros.model`.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from typing import Any, Optional

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from . import participant
from ..core.model import PROJ_CLOSED, PROJ_OPEN, Damper, PiecewiseLinearInput
from ..core.params import NODE_NAME, SPECS, ModelParams, NodeSettings, Spec, validate_settings
from ..core.simulate import advance_along

__all__ = ["DamperNode", "ParameterStartupError", "main"]

# Knots kept on the node's input line: one per tick with a new sample, trimmed to the
# model's time after every step, so it only grows while the model lags (at most
# input_timeout + max_substeps * dt, then the lag is dropped); this is a memory bound only.
_TRACK_KEEP = 1 << 16


class ParameterStartupError(RuntimeError):
    """The parameters given at start-up are refused; the message names parameter, value and range."""


def _descriptor(spec: Spec) -> ParameterDescriptor:
    unit = f" [{spec.unit}]" if spec.unit not in ("", "1") else ""
    d = ParameterDescriptor(description=f"{spec.description}{unit}",
                            additional_constraints=f"allowed: {spec.range_text()}",
                            read_only=spec.read_only)
    if spec.closed_range and spec.kind is float:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo), to_value=float(spec.hi))]
    elif spec.closed_range and spec.kind is int:
        d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
    return d


class DamperNode(Node):
    """The damper as a live force source. See the module docstring for the interfaces."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        # Validate before declaring, so values from the parameter file are checked too.
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self._declaring = True
        self._refusal: Optional[str] = None  # the reason of the last refusal by our own callback
        for spec in SPECS.values():
            try:
                self.declare_parameter(spec.name, spec.default, _descriptor(spec))
            except ParameterException as exc:  # refused by our callback, or by rclpy (type, range)
                raise ParameterStartupError(
                    self._refusal or f"parameter '{spec.name}': {exc}; allowed: {spec.range_text()}") from None
        self._declaring = False
        values = self._values()
        try:
            self.params = ModelParams.from_mapping(values)
            self.settings = NodeSettings.from_mapping(values)
            self._derive()
            validate_settings(self.params, self.settings)
        except ValueError as exc:
            raise ParameterStartupError(str(exc)) from None
        self._pending: Optional[ModelParams] = None

        self.damper = Damper(self.params)
        self._dt_ns = self.params.dt_ns
        self._clock = self.get_clock()  # ROS time: /clock with use_sim_time
        self._clock_handle = self._clock.handle
        self._sim_time = bool(self.get_parameter("use_sim_time").value)  # kept up to date in the post-set callback
        self._track = PiecewiseLinearInput(keep=_TRACK_KEEP)
        self._model_ns = 0
        self._v_m = 0.0
        self._anchored = False
        self._reset_requested = False
        # input bookkeeping
        self._latest: Optional[tuple[int, float]] = None  # (receive time ns, u_m) of the last accepted sample
        self._stale = False
        self.stats = dict(received=0, accepted=0, rejected_nonfinite=0, rejected_displacement=0,
                          rejected_velocity=0, ticks=0, overruns=0, steps=0, dropped_steps=0,
                          reanchors=0, clock_jumps=0, model_faults=0, published=0,
                          ticks_without_sample=0, ticks_with_several=0, duplicates=0)
        self._period_marks = dict(self.stats)
        self._last_diag_ns: Optional[int] = None
        self._substeps_last = 0
        self._accepted_at_tick = 0
        self._stale_logged_ns = 0

        # reliable (default) or sensor-data style best effort; the depth is ours either way
        reliability = (ReliabilityPolicy.BEST_EFFORT if self.settings.input_qos == "sensor_data"
                       else ReliabilityPolicy.RELIABLE)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.settings.input_depth,
                         reliability=reliability)
        self.sub = self.create_subscription(Float64, "displacement", self._on_displacement, qos)
        self.pub_force = self.create_publisher(Float64, "force", 10)
        self.pub_e_u = self.create_publisher(Float64, "energy/upper", 10)
        self.pub_e_l = self.create_publisher(Float64, "energy/lower", 10)
        # without rclpy's default QoS-event handlers (an incompatible /diagnostics subscriber is not
        # logged): each handler is a waitable that the SingleThreadedExecutor visits on every spin
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10,
                                              event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self.srv_reset = self.create_service(Trigger, "~/reset", self._on_reset)
        self._msg_force, self._msg_e_u, self._msg_e_l = Float64(), Float64(), Float64()
        self._input_mode = self.settings.step_on == "input"
        # timer mode: a tick at publish_rate steps and publishes; input mode: every sample does
        self.timer = None if self._input_mode else self.create_timer(1.0 / self.settings.publish_rate,
                                                                      self._on_tick)
        # diagnostics: from the tick in timer mode (one timer less for the executor to wait on,
        # which the SingleThreadedExecutor pays for on every spin), from their own timer in input mode
        self._diag_period_ns = int(self.settings.diagnostics_period * 1e9)
        self._next_diag_ns: Optional[int] = None  # the first tick publishes at once
        self.diag_timer = (self.create_timer(self.settings.diagnostics_period, self._publish_diagnostics)
                           if self._input_mode else None)
        self.get_logger().info(
            f"damper model ready: dt = {self.params.dt:g} s, publish_rate = {self.settings.publish_rate:g} Hz, "
            f"waiting for '{self.sub.topic_name}'")

    # ------------------------------------------------------------------
    # Parameters
    # ------------------------------------------------------------------
    def _derive(self) -> None:
        """Figures the hot path uses, derived once per settings change (dt is read-only)."""
        st = self.settings
        self._timeout_ns = int(st.input_timeout * 1e9)  # input_timeout, ns
        self._tick_s = 1.0 / st.publish_rate  # tick period, s
        self._max_u, self._max_v, self._timeout_s = st.max_displacement, st.max_velocity, st.input_timeout
        self._cap = st.max_substeps
        # a lag (in steps) beyond which timer mode drops instead of carrying: input_timeout + max_substeps dt
        self._carry_limit = (self._timeout_ns + st.max_substeps * self.params.dt_ns) // self.params.dt_ns

    def _values(self) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in SPECS}

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate with the core's rules; during declaration single values, afterwards the whole set."""
        changes = {}
        for p in parameters:
            if p.name not in SPECS:
                continue  # e.g. use_sim_time, qos overrides: not ours
            try:
                changes[p.name] = SPECS[p.name].check(p.value)
            except ValueError as exc:
                self._refusal = str(exc)
                return SetParametersResult(successful=False, reason=str(exc))
        if self._declaring or not changes:
            return SetParametersResult(successful=True)
        candidate = {**self._values(), **changes}
        try:
            validate_settings(ModelParams.from_mapping(candidate), NodeSettings.from_mapping(candidate))
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, parameters: list[Parameter]) -> None:
        """Accepted values: physical parameters apply from the next tick, node settings at once."""
        if self._declaring:
            return
        for p in parameters:
            if p.name == "use_sim_time":
                self._sim_time = bool(p.value)
        names = {p.name for p in parameters if p.name in SPECS}
        if not names:
            return
        values = self._values()
        self.settings = NodeSettings.from_mapping(values)
        self._derive()
        if any(SPECS[n].group != "node" for n in names):
            self._pending = ModelParams.from_mapping(values)  # applied at the next tick or reset
        self.get_logger().info("parameters changed: " + ", ".join(
            f"{n} = {values[n]!r}" for n in sorted(names)))

    # ------------------------------------------------------------------
    # Input
    # ------------------------------------------------------------------
    def _now_ns(self) -> int:
        """The node clock's time (ROS time: /clock with use_sim_time), ns.

        Without sim time, ROS time is the system clock (rcl reads CLOCK_REALTIME, as
        ``time.time_ns()`` does), read directly; with it, the clock's rcl handle is read
        as ``Clock.now()`` does, without building a ``Time`` object (twice per sample and
        tick; the clock rows of the callbacks table in BENCHMARKS.md).
        """
        if not self._sim_time:
            return time.time_ns()
        handle = self._clock_handle
        with handle:
            return handle.get_now().nanoseconds

    def _on_displacement(self, msg: Float64) -> None:
        """Accept or reject one sample; in ``step_on: input`` mode step and publish at once."""
        u = msg.data
        stats = self.stats
        stats["received"] += 1
        if not math.isfinite(u):
            stats["rejected_nonfinite"] += 1
            return
        if abs(u) > self._max_u:
            stats["rejected_displacement"] += 1
            return
        now = self._now_ns()
        previous = self._latest
        if previous is not None:
            t_ref, u_ref = previous
            gap = (now - t_ref) * 1e-9
            # implied speed against the last accepted sample, over at least one tick (samples
            # between two ticks are collapsed anyway); not checked across a stale gap
            span = gap if gap > self._tick_s else self._tick_s
            if gap <= self._timeout_s and abs(u - u_ref) / span > self._max_v:
                stats["rejected_velocity"] += 1
                return
            if u == u_ref:
                stats["duplicates"] += 1  # a repeated value: harmless (a held sensor), counted
        stats["accepted"] += 1
        self._latest = (now, u)
        if self._input_mode:
            self._step_on_input(now, u, previous)

    # ------------------------------------------------------------------
    # Stepping
    # ------------------------------------------------------------------
    def _anchor(self, now: int, u: float) -> None:
        """(Re)start the model at rest relative to ``u``, at time ``now``."""
        self.damper.reset(u)
        self._track = PiecewiseLinearInput(keep=_TRACK_KEEP)
        self._track.push(now, u)
        self._model_ns = now
        self._v_m = 0.0
        self._anchored = True

    def _restart_if_needed(self, now: int, u: float) -> bool:
        """Anchor at ``(now, u)`` before the first step, after a reset request, or if the clock went back."""
        if self._anchored and not self._reset_requested and now >= self._model_ns:
            return False
        if self._anchored and not self._reset_requested:
            self.stats["clock_jumps"] += 1
            self.get_logger().warn("clock went backwards: model re-anchored at the latest sample")
        self._reset_requested = False
        self._anchor(now, u)
        return True

    def _apply_pending(self) -> None:
        if self._pending is not None:
            self.damper.set_params(self._pending)
            self.params, self._pending = self._pending, None

    def _on_tick(self) -> None:
        """Advance the model along the input line and publish once.

        A tick that brought a new sample adds the knot ``(now, latest sample)`` and
        advances the model towards now.  A tick without one adds no knot: the model
        advances only to the last knot and then waits for the input, so a late sample,
        a stalled source or a burst after a stall is a line of its true mean slope,
        never a hold-then-jump (a false velocity spike).  Once the input is stale,
        u_m is held from the last knot and the model steps on to now.  At most
        ``max_substeps`` steps per tick; the rest is carried (see :meth:`_advance_to`).
        """
        now = self._now_ns()
        stats = self.stats
        stats["ticks"] += 1
        due = self._next_diag_ns
        if due is None or now >= due or now < due - self._diag_period_ns:  # (or the clock went back)
            self._next_diag_ns = now + self._diag_period_ns
            self._publish_diagnostics()
        if self._latest is None:
            return  # waiting for the first sample: nothing is published
        if self._pending is not None:
            self._apply_pending()
        accepted = stats["accepted"]
        new = accepted - self._accepted_at_tick  # input/tick alignment, for diagnostics
        self._accepted_at_tick = accepted
        if new == 0:
            stats["ticks_without_sample"] += 1
        elif new > 1:
            stats["ticks_with_several"] += 1
        t_sample, u = self._latest  # while stale this is the held value
        stale = now - t_sample > self._timeout_ns
        if stale and (not self._stale or now - self._stale_logged_ns > 5_000_000_000):
            self._stale_logged_ns = now  # (rclpy's throttled logging inspects the stack on every call)
            self.get_logger().warn(f"input '{self.sub.topic_name}' stale for {(now - t_sample) * 1e-9:.3g} s "
                                   f"(> input_timeout = {self.settings.input_timeout:g} s): holding "
                                   f"u_m = {u:.6g} m")
        elif not stale and self._stale and self._anchored:
            self._reanchor(u)
        self._stale = stale
        if not self._restart_if_needed(now, u):
            if new or stale:
                self._track.push(now, u)  # stale: u is the held value, the last knot's
                self._advance_to(now)
            else:
                self._advance_to(self._track.last[0])  # catch up to the last knot, then wait
        self._publish()

    def _step_on_input(self, now: int, u: float, previous: Optional[tuple[int, float]]) -> None:
        """``step_on: input``: advance the model by this sample's own elapsed time and publish."""
        self.stats["ticks"] += 1
        self._apply_pending()
        restarted = self._restart_if_needed(now, u)
        if not restarted and previous is not None and now - previous[0] > self._timeout_ns:
            # resumed after a stale gap: translate (no impulse) and restart the line at this sample
            self._reanchor(u, at_ns=now)
            self._model_ns = now
            self._v_m = 0.0
        elif not restarted:
            self._advance(now, u)
        self._stale = False
        self._publish()

    def _reanchor(self, u: float, at_ns: Optional[int] = None) -> None:
        """Samples resumed after a stale gap: translate the model by the jump (no velocity impulse).

        The displacement during the gap is unknown; it is taken as a slow motion that
        the sub-pistons followed, so their relative positions and velocities are kept
        (:meth:`Damper.translate`) and the input line restarts at the new value, from
        ``at_ns`` (default: the last knot).
        """
        t_last, held = self._track.last
        shift = u - held
        self.damper.translate(shift)
        self._track = PiecewiseLinearInput(keep=_TRACK_KEEP)
        self._track.push(t_last if at_ns is None else at_ns, u)
        self.stats["reanchors"] += 1
        self.get_logger().info(f"input resumed: model translated by {shift:.6g} m (no velocity impulse)")

    def _advance(self, now: int, u: float) -> None:
        """``step_on: input``: add the sample and step to it (no backlog is carried: no tick would take it)."""
        self._track.push(now, u)
        self._advance_to(now, carry=False)

    def _advance_to(self, target_ns: int, carry: bool = True) -> None:
        """Step the model along the input line towards ``target_ns``, at most ``max_substeps`` steps.

        A call that needs more steps is an overrun.  With ``carry`` (timer mode) the
        rest is carried, and the model lags (``model_lag_s``) until later ticks catch
        up; only a lag beyond ``input_timeout + max_substeps * dt`` (a process
        descheduled for that long) is dropped.  Without it (input mode, where nothing
        but the next sample would step the model) everything beyond ``max_substeps`` is
        dropped at once, so each sample's output is at the sample's time.  A drop skips
        that stretch of the input by a translation, which keeps gaps, velocities and
        F_d, so it adds no force jump (counted in ``dropped_steps``).  The remainder
        below one ``dt`` carries to the next call.
        """
        dt_ns = self._dt_ns
        cap = self._cap
        behind = (target_ns - self._model_ns) // dt_ns
        if behind > cap:
            self.stats["overruns"] += 1
            limit = self._carry_limit if carry else cap
            if behind > limit:
                skip = behind - cap
                t_new = self._model_ns + skip * dt_ns
                self.damper.translate(self._track.value(t_new) - self.damper.u_m)
                self._model_ns = t_new
                self.stats["dropped_steps"] += skip
                behind = cap
        n = max(0, min(behind, cap))  # 0 when the target is less than one dt ahead (or behind)
        if n:
            _, self._v_m = advance_along(self.damper, self._track, self._model_ns, n, dt_ns)
            self._model_ns += n * dt_ns
            self._track.trim(self._model_ns)
        self._substeps_last = n
        self.stats["steps"] += n

    def _publish(self) -> None:
        d = self.damper
        F = d.force(self._v_m)
        E_u, E_l = d.ledger_u.E, d.ledger_l.E
        if not (math.isfinite(F) and math.isfinite(E_u) and math.isfinite(E_l)):
            # Never expected (the core keeps every state finite); defined anyway: publish
            # nothing, restart the model at the held input, report ERROR.
            self.stats["model_faults"] += 1
            self.get_logger().error("non-finite model output: nothing published, model re-anchored")
            self._reset_requested = True
            return
        self._msg_force.data = F
        self.pub_force.publish(self._msg_force)
        if self.stats["published"] % self.settings.energy_every == 0:  # energies: every Nth output
            self._msg_e_u.data = E_u
            self._msg_e_l.data = E_l
            self.pub_e_u.publish(self._msg_e_u)
            self.pub_e_l.publish(self._msg_e_l)
        self.stats["published"] += 1

    # ------------------------------------------------------------------
    # Service and diagnostics
    # ------------------------------------------------------------------
    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Restore the initial state from the current parameters, at the latest input sample."""
        self._apply_pending()
        response.success = True
        if self._latest is None:
            response.message = "nothing to reset: no displacement received yet"
            return response
        p, u = self.params, self._latest[1]
        self._anchor(self._now_ns(), u)
        response.message = (f"reset: sub-pistons to their initial values (u_u0 = {p.u_u0!r} m, v_u0 = "
                            f"{p.v_u0!r} m/s, u_l0 = {p.u_l0!r} m, v_l0 = {p.v_l0!r} m/s) relative to "
                            f"u_m = {u!r} m; model time, energy ledgers, projection and lock counters "
                            f"cleared; input statistics kept")
        self.get_logger().info(response.message)
        return response

    def diagnostics(self) -> DiagnosticStatus:
        """The node's status: level, message and the figures a rig operator needs."""
        now = self._now_ns()
        s, mark = self.stats, self._period_marks
        span = (now - self._last_diag_ns) * 1e-9 if self._last_diag_ns is not None else 0.0
        rate = (lambda k: (s[k] - mark[k]) / span if span > 0 else 0.0)
        d = self.damper
        rejected_now = sum(s[k] - mark[k] for k in ("rejected_nonfinite", "rejected_displacement",
                                                      "rejected_velocity"))
        dropped_now = s["dropped_steps"] - mark["dropped_steps"]
        lag_ns = now - self._model_ns if self._anchored else 0
        level, msgs = DiagnosticStatus.OK, []
        if self._latest is None:
            level, state = DiagnosticStatus.WARN, "waiting"
            msgs.append(f"waiting for the first sample on {self.sub.topic_name}")
        elif self._stale or now - self._latest[0] > self._timeout_ns:
            level, state = DiagnosticStatus.WARN, "stale"
            msgs.append(f"input stale: no sample for {(now - self._latest[0]) * 1e-9:.3g} s, u_m held")
        else:
            state = "running"
        if rejected_now:
            level = max(level, DiagnosticStatus.WARN)
            msgs.append(f"{rejected_now} samples rejected")
        if dropped_now:
            level = max(level, DiagnosticStatus.WARN)
            msgs.append(f"{dropped_now} model steps dropped (the node fell behind by more than "
                        f"input_timeout + max_substeps dt)")
        if lag_ns > self.settings.max_substeps * self._dt_ns:
            level = max(level, DiagnosticStatus.WARN)
            msgs.append(f"model {lag_ns * 1e-6:.3g} ms behind the clock (late input, or catching up)")
        if self._anchored and d.locked:
            level = DiagnosticStatus.ERROR
            msgs.append("hydraulic lock: both channels closed, C_m held at C_m_max")
        if s["model_faults"] - mark["model_faults"]:
            level = DiagnosticStatus.ERROR
            msgs.append("non-finite model output suppressed")
        publishers = self.sub.get_publisher_count()
        if publishers > 1:
            level = max(level, DiagnosticStatus.WARN)
            msgs.append(f"{publishers} publishers on {self.sub.topic_name}: their samples interleave")
        if not msgs:
            msgs.append("running")
        age = (now - self._latest[0]) * 1e-9 if self._latest is not None else float("nan")
        kv = {
            "state": state,
            "input_rate_hz": f"{rate('accepted'):.1f}",
            "input_age_s": f"{age:.4f}" if math.isfinite(age) else "none",
            "step_on": self.settings.step_on,
            "tick_rate_hz": f"{rate('ticks'):.1f}",
            "substeps_per_tick": str(self._substeps_last),
            "steps_per_s": f"{rate('steps'):.0f}",
            "overruns": str(s["overruns"]),
            "dropped_steps": str(s["dropped_steps"]),
            "input_publishers": str(publishers),
            "samples_received": str(s["received"]),
            "duplicate_samples": str(s["duplicates"]),
            "samples_accepted": str(s["accepted"]),
            "rejected_nonfinite": str(s["rejected_nonfinite"]),
            "rejected_displacement": str(s["rejected_displacement"]),
            "rejected_velocity": str(s["rejected_velocity"]),
            "proj_upper_closed": str(d.proj_counts[("u", PROJ_CLOSED)]),
            "proj_upper_open": str(d.proj_counts[("u", PROJ_OPEN)]),
            "proj_lower_closed": str(d.proj_counts[("l", PROJ_CLOSED)]),
            "proj_lower_open": str(d.proj_counts[("l", PROJ_OPEN)]),
            "energy_residual_upper_J": f"{d.ledger_u.residual:.6g}",
            "energy_residual_lower_J": f"{d.ledger_l.residual:.6g}",
            "projection_defect_upper_J": f"{d.ledger_u.P:.6g}",
            "projection_defect_lower_J": f"{d.ledger_l.P:.6g}",
            "lock": "true" if (self._anchored and d.locked) else "false",
            "lock_steps": str(d.lock_steps),
            "gap_upper_m": f"{d.t_u:.6g}",
            "gap_lower_m": f"{d.t_l:.6g}",
            "model_time_s": f"{d.t:.4f}",
            "model_lag_s": f"{lag_ns * 1e-9:.4f}" if self._anchored else "none",
            "ticks_without_sample": str(s["ticks_without_sample"]),
            "ticks_with_several_samples": str(s["ticks_with_several"]),
            "reanchors": str(s["reanchors"]),
            "clock_jumps": str(s["clock_jumps"]),
            "model_faults": str(s["model_faults"]),
        }
        status = DiagnosticStatus(level=level, name=self.get_fully_qualified_name(),
                                  message="; ".join(msgs), hardware_id="damper_ros")
        status.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
        return status

    def _publish_diagnostics(self) -> None:
        status = self.diagnostics()
        self._period_marks = dict(self.stats)
        self._last_diag_ns = self._now_ns()
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)


# ----------------------------------------------------------------------
# Entry point
# ----------------------------------------------------------------------

class _StopRequest:
    """SIGINT/SIGTERM handler that only records the request.

    rclpy's own handler chains to Python's default SIGINT handler, which raises
    KeyboardInterrupt inside whatever callback runs; the EventsExecutor then logs it
    as a callback failure with a stack trace.  Recording the signal and leaving the
    spin loop between callbacks gives a clean exit with status 0.
    """

    def __init__(self) -> None:
        self.requested = False
        self._old = {sig: signal.signal(sig, self._handle) for sig in (signal.SIGINT, signal.SIGTERM)}

    def _handle(self, signum: int, frame: Any) -> None:
        self.requested = True

    def restore(self) -> None:
        for sig, handler in self._old.items():
            signal.signal(sig, handler)


def _spin(node: DamperNode, stop: _StopRequest) -> None:
    """Spin until a stop request or shutdown, with the configured executor, as a ``spin_once`` loop.

    A loop (rather than ``executor.spin()``) because ``EventsExecutor().spin()`` was
    seen to run no callbacks and ignore signals with these Jazzy wheels, while
    ``spin_once`` works; the same loop serves the SingleThreadedExecutor.
    """
    if node.settings.executor == "events":
        from rclpy.experimental import EventsExecutor  # noqa: PLC0415

        executor = EventsExecutor(context=node.context)
    else:
        executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not stop.requested and node.context.ok():
            executor.spin_once(timeout_sec=0.1)
    except _rclpy.RCLError:
        if node.context.ok():  # else: the context was shut down under us, a clean stop
            raise
    finally:
        executor.shutdown(timeout_sec=1.0)


def _warn_foreign_parameter_files(argv: list[str], node: Node) -> None:
    """ROS silently ignores a parameter file section keyed by another node name: say so."""
    import yaml  # noqa: PLC0415

    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]
    name = node.get_name()
    for path in files:
        try:
            with open(path, encoding="utf-8") as fh:
                keys = list(yaml.safe_load(fh) or {})
        except (OSError, yaml.YAMLError, TypeError):
            continue  # rcl has already refused what it cannot read
        if not any("*" in str(k) or str(k).rstrip("/").split("/")[-1] == name for k in keys):
            node.get_logger().warn(
                f"parameter file {path} has no section for node '{name}' (keys: "
                f"{', '.join(map(str, keys)) or 'none'}): ROS ignores it; defaults are used")


def main(args: Optional[list[str]] = None) -> int:
    """``damper_node [--ros-args ...]``: run until Ctrl-C or SIGTERM (exit 0)."""
    stop = _StopRequest()  # first: a signal during rclpy.init or the node's start-up is honoured too
    participant_note = participant.apply()  # before the DDS participant exists (it comes with the node)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    status = 0
    try:
        node = DamperNode()
        node.get_logger().info(participant_note)
        _warn_foreign_parameter_files(sys.argv if args is None else args, node)
        _spin(node, stop)
    except ParameterStartupError as exc:
        print(f"damper_node: error: invalid parameters: {exc}", file=sys.stderr)
        status = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()
    return status


if __name__ == "__main__":
    sys.exit(main())
