# Copyright 2026 damper_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
The stream policy: how timed samples and clock ticks become model steps and outputs.

:class:`LiveStepper` owns every rule between a displacement stream and the
model; the node, the offline replay (:func:`damper_ros.core.simulate.run_samples`),
the tests and the benchmarks all call it.  It reads no clock: every call
carries its time in integer nanoseconds.

* :meth:`LiveStepper.on_sample` accepts or rejects a sample (non-finite,
  beyond ``max_displacement``, implying a speed beyond ``max_velocity``); with
  ``step_on: input`` it steps the model to the sample and returns the output.
* :meth:`LiveStepper.on_tick` (``step_on: timer``) advances the model along
  the input line and returns the output of the tick.

The rules (each one is a method of its own below):

* With receipt times (``knots='tick'``), a tick that brought a sample adds the
  knot ``(tick time, latest sample)`` and steps towards the tick; a tick without
  one steps only to the last knot and waits, so a late sample or a burst after a
  stall is a line of its true mean slope, not a hold-then-jump.
* With the samples' own times (``knots='sample'``), every sample is a knot at its
  time and a tick steps the model to the latest sample: each output is the force
  at a known model time (``Output.t_ns``), whatever the delivery jitter.  A sample
  not after the previous one is rejected; times that go back by more than
  ``input_timeout`` are a restarted source and re-anchor the model.
* Input older than ``input_timeout`` is stale: ``u_m`` is held and the model
  steps on; when samples resume, the model is translated by the jump (no
  velocity impulse) and the input line restarts.
* At most ``max_substeps`` steps per call.  Timer mode carries the rest (the
  model lags) up to ``input_timeout + max_substeps dt``; beyond that, and in
  input mode at once, the start of the stretch is skipped by a translation,
  unless samples hold the whole stretch (a stall of the node, not of the
  input): timer mode then steps through it, ``input_timeout + max_substeps dt``
  a call, and drops nothing.
* Timed by stamps made after sampling (``input_stamp`` clock or source), the
  first sample's force waits for the samples after it (``FIRST_WAIT_NS``), and is
  the model's just after it, at the first segment's velocity.
* The clock going backwards, or a reset, re-anchors the model at rest at the
  latest sample.
* A non-finite output (never expected) is suppressed and re-anchors the model.
* With ``max_force`` set, a force beyond it is clamped to it, counted and reported as ERROR.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import enum
import math
from typing import Callable, NamedTuple, Optional

from .inputs import PiecewiseLinearInput
from .model import Damper, PROJ_CLOSED, PROJ_OPEN, StepReport
from .params import ModelParams, NodeSettings
from .stamps import CATCH_UP_SPACING, FIRST_LEAST, FIRST_WAIT_NS, SampleTimes

__all__ = [
    'Health',
    'LiveStepper',
    'Output',
    'StreamCounters',
    'TraceFn',
    'Verdict',
    'advance_along',
]

#: Knots kept on the input line; it is trimmed to the model's time after every step, so it
#: grows only while the model lags (a memory bound, never reached in normal operation).
TRACK_KEEP = 1 << 16
#: Where the knots of the input line lie: ``tick``, at the tick that takes a sample (the
#: times are receipt times, so a sample is placed when the model can use it); ``sample``, at
#: each sample's own time (the times are when the samples were taken).
KNOT_MODES = ('tick', 'sample')
#: At most this many tick periods are caught up by one late tick (one output each); a longer
#: stall restarts the tick grid (the missed periods are counted as skipped).
TICK_CATCHUP = 10
#: ``~/reset`` is refused when the reset state's force differs from the one being published
#: by more than this, N: a smaller step is below the force noise of a rig's actuator, a
#: larger one is a jolt it follows.
RESET_FORCE_STEP_N = 1.0
#: How often a continuing stale input is logged again, ns.
STALE_LOG_NS = 5_000_000_000
#: Timer mode: the longest stall whose backlog is stepped from the model as it was when the
#: input went stale (:meth:`LiveStepper._rewind`), ns.  Its steps are taken in one tick:
#: 2 s at dt = 0.1 ms is 20,000 steps, about 7 ms of the compiled kernel (0.32 us a step);
#: a longer stall is bridged by a translation, as a gap without a backlog is.  It also
#: bounds the held stretch a late tick steps through (:meth:`LiveStepper._advance_to`).
REWIND_SPAN_NS = 2_000_000_000
#: ... and the most samples that backlog keeps (2 s at 10 kHz): the memory bound.
REWIND_SAMPLES = 20_000
#: Timed by a stamp made after sampling (``input_stamp`` clock or source), the first sample's
#: force waits for the samples after it, at most FIRST_WAIT_NS (stamps.py), ns
#: (:class:`_FirstWait`).  The
#: model starts at rest at the first sample, and the offline force jumps to the main
#: piston's at the first segment's velocity right after it, so a force of the model at rest
#: is right only within a model step of the instant; a first stamp published later than
#: that (a rig's first publish call with a cold cache, or beside a busy core: 0.2-0.9 ms,
#: captured over DDS) made it 13.8 % of Case 2's offline max|F| wrong.  A 100 Hz rig's second
#: sample comes 10 ms after the first, this one 5 ms late too; a single sample (``ros2 topic
#: pub --once``), a slower rate or a rig stalled after its first sample gets the force at
#: rest after the wait, within the 20 ms beyond one period that a first force may take (with
#: the input-mode poll of 5 ms).
#: Stamps and sequence numbers lie below this in magnitude: the rmw's types are int64 stamps
#: and uint64 sequence numbers (an rmw without them reports 2^64 - 1); a value beyond is
#: taken as no stamp or no sequence number (the sample clock's hulls are int64, _hull.c).
INT64_END = 1 << 63
#: Diagnostic levels, as diagnostic_msgs/DiagnosticStatus numbers them.
OK, WARN, ERROR = 0, 1, 2

#: ``trace(model_ns, v_m, report)`` after every single step (offline replays record rows).
TraceFn = Callable[[int, float, StepReport], None]
#: ``log(level, message)`` for the events a user should see (the node maps it to its logger).
LogFn = Callable[[int, str], None]


class Verdict(enum.Enum):
    """What :meth:`LiveStepper.on_sample` did with a sample."""

    ACCEPTED = 'accepted'
    NONFINITE = 'rejected: not a finite number'
    DISPLACEMENT = 'rejected: abs(u_m) beyond max_displacement'
    VELOCITY = 'rejected: implies a speed beyond max_velocity'
    ORDER = 'rejected: not after the previous sample'
    NO_JOINT = 'rejected: joint_name not in the message'
    MISMATCH = 'rejected: name and position of different lengths'
    NO_STAMP = 'rejected: header.stamp is zero or not a time (nanosec >= 1e9)'
    DUPLICATE_JOINT = 'rejected: joint_name appears more than once in the message'
    STAMP = 'rejected: its stamp cannot be true (after its receipt, or stale on arrival)'
    FOREIGN = "rejected: from another writer than the input's owner"
    HELD = 'held: late after a silence, timed once the samples after it tell why'


class Output(NamedTuple):
    """One output: F_d (2.9) in N and the energies (3.5) in J at model time ``t_ns``."""

    t_ns: int
    F: float
    E_u: float
    E_l: float


@dataclass
class StreamCounters:
    """Counts of everything the stepper did; :meth:`minus` gives the counts of a period."""

    received: int = 0
    accepted: int = 0
    rejected_nonfinite: int = 0
    rejected_displacement: int = 0
    rejected_velocity: int = 0
    rejected_order: int = 0
    rejected_message: int = 0
    rejected_stamp: int = 0
    samples_foreign: int = 0
    samples_lost: int = 0
    samples_held: int = 0
    time_shifts: int = 0
    resyncs: int = 0
    duplicates: int = 0
    ticks: int = 0
    ticks_without_sample: int = 0
    ticks_with_several: int = 0
    ticks_caught_up: int = 0
    ticks_waiting: int = 0
    ticks_skipped: int = 0
    overruns: int = 0
    steps: int = 0
    dropped_steps: int = 0
    reanchors: int = 0
    rewinds: int = 0
    stale_episodes: int = 0  # times the input went stale (a gap beyond the stale bound)
    clock_jumps: int = 0
    model_faults: int = 0
    forces_clamped: int = 0
    published: int = 0

    def copy(self) -> 'StreamCounters':
        """Return a snapshot."""
        return dataclasses.replace(self)

    def minus(self, mark: 'StreamCounters') -> 'StreamCounters':
        """Return the counts since the snapshot ``mark``."""
        return StreamCounters(
            **{
                f.name: getattr(self, f.name) - getattr(mark, f.name)
                for f in dataclasses.fields(self)
            }
        )

    @property
    def rejected(self) -> int:
        """Return all rejected samples."""
        return (self.rejected_nonfinite + self.rejected_displacement + self.rejected_velocity
                + self.rejected_order + self.rejected_message + self.rejected_stamp)


class Health(NamedTuple):
    """The stepper's state for diagnostics: a level (OK, WARN, ERROR), a word and the reasons."""

    level: int
    state: str
    messages: list


def advance_along(
    d: Damper, track: PiecewiseLinearInput, model_ns: int, n: int, dt_ns: int
) -> tuple[StepReport, float]:
    """
    Step ``d`` ``n`` times from ``model_ns`` along ``track``; return the report and v_m.

    ``u_m`` at each half and end time comes from the piecewise-linear input;
    ``v_m`` (m/s) is the slope of the segment holding the last end time.
    """
    rep = d.advance(*track.half_end(model_ns, dt_ns, n))
    return rep, track.slope(model_ns + n * dt_ns)


class _Checkpoint:
    """
    Timer mode: the model as the input went stale, and the samples timed after it since.

    A stalled writer's backlog (its samples sent late, each timed at its own instant) is
    the input of the stale stretch: :meth:`LiveStepper._rewind` steps the model through it
    from this state.  ``full`` once the backlog outgrows ``REWIND_SPAN_NS`` or
    ``REWIND_SAMPLES`` (it is then dropped: the translation bridges the stall).
    """

    __slots__ = ('model_ns', 'v_m', 'state', 'track', 'samples', 'full')

    def __init__(self, model_ns: int, v_m, state: tuple, track: PiecewiseLinearInput) -> None:
        self.model_ns, self.v_m, self.state, self.track = model_ns, v_m, state, track
        self.samples: list[tuple[int, object]] = []
        self.full = False

    def add(self, t_ns: int, u) -> None:
        """Keep a sample of the backlog (from the state's time on), within the bounds."""
        if self.full or t_ns <= self.track.last[0]:
            return
        if (t_ns - self.model_ns > REWIND_SPAN_NS
                or len(self.samples) >= REWIND_SAMPLES):
            self.full, self.samples = True, []
            return
        self.samples.append((t_ns, u))

    def shift(self, shift_ns: int) -> None:
        """Relabel every time it holds by ``shift_ns``, as :meth:`LiveStepper.shift_time`."""
        self.model_ns += shift_ns
        self.track.shift(shift_ns)
        self.samples = [(t + shift_ns, u) for t, u in self.samples]


class _FirstWait:
    """
    The first sample while its force waits (``FIRST_WAIT_NS``), and what came after it.

    Answered with the velocity of the first segment, ``(u_2 - u_1) / T`` per sample step,
    ``T`` the longer of the least stamp span a step from the first sample to any later one
    (:meth:`observe`) and the young clock's period once it holds ``FIRST_LEAST`` samples.  A
    first stamp late by 0.6 ms at 1 kHz shortens the span by as much (its line skips one
    late end: the period does not), and the samples of a catch-up burst give a period of
    microseconds (their stamps are bunched): a span too short gives the rod a velocity it
    never had, one too long a force between the model's at rest and the true one.  A writer
    that froze in its first publish (97 ms, captured over DDS at 100 Hz) stamps its next
    samples as it catches up, so the first two span the freeze; the answer waits while the
    samples come as such a run (:meth:`catching_up`), within ``FIRST_WAIT_NS``, and its end
    gives the period.  So it waits while they are *received* as a run: a first delivery that
    waited (the first samples delivered together, beyond the stale bound) comes with stamps
    at the period and receipts microseconds apart, and the sample clock moves the first
    sample's time earlier with each of them (``ClockTiming._follow_line``): answered within
    the run, the first force was labelled up to the delivery's delay late.  At 100 Hz the
    span is off by the first stamp's delay, a few per cent of it.  The force just after the
    first sample is then the model's whatever that stamp's delay: the sub-pistons at rest,
    the main piston at that velocity.
    """

    __slots__ = ('t_ns', 'u', 'stamps', 'seq', 'u_second', 'taken', 'bound_ns', 'spacing_ns',
                 'received_ns', '_newest')

    def __init__(self, t_ns: int, u, stamps: tuple[int, Optional[int]],
                 seq: Optional[int]) -> None:
        self.t_ns, self.u = t_ns, u
        self.stamps = stamps  # its (receipt, source stamp), ns
        self.seq = seq  # its publication sequence number, if any
        self.u_second = None  # the second sample's u_m, once it came
        self.taken = 1  # samples taken by the clock since the first, the first included
        self.bound_ns = math.inf  # the least stamp span a sample step since the first
        self.spacing_ns = math.inf  # the newest sample's stamp span a step from the one before
        self.received_ns = math.inf  # ... and its receipt span a step from the one before
        # (steps since the first, stamp, receipt) of the newest
        self._newest: tuple[int, int, int] = (0, 0, 0)

    def observe(self, seq: Optional[int], stamps: tuple[int, Optional[int]]) -> None:
        """
        Take a later sample's stamps into the first segment's span a sample step.

        The stamps of sample k lie on or after its instant and the first one's at most its
        delay after its own, so ``(s_k - s_1) / (k - 1)`` bounds the period from above but
        for the first's delay; the least such bound is the span used (source stamps, else
        receipts; steps by sequence number, else by count).  A catch-up run after a stall
        of the writer's (samples stamped as it publishes its backlog) brings it down to the
        period as the run ends: its newest sample is the nearest to its instant.
        """
        (r1, s1), (r, s) = self.stamps, stamps
        stamp, first = (s, s1) if s1 is not None and s is not None else (r, r1)
        k = (seq - self.seq if seq is not None and self.seq is not None and seq > self.seq
             else self.taken - 1)
        if k <= 0:
            return
        self.bound_ns = min(self.bound_ns, (stamp - first) / k)
        k0, s0, r0 = self._newest if self._newest[0] else (0, first, r1)
        self.spacing_ns = (stamp - s0) / (k - k0) if k > k0 else 0.0
        self.received_ns = (r - r0) / (k - k0) if k > k0 else 0.0
        self._newest = (k, stamp, r)

    def catching_up(self) -> bool:
        """Return True while the newest samples are sent or received as a run."""
        return min(self.spacing_ns, self.received_ns) < CATCH_UP_SPACING * self.bound_ns


class _Rules(NamedTuple):
    """The settings as the hot path uses them, derived once per change."""

    timeout_ns: float  # input_timeout, ns (inf: never stale)
    max_u: float  # m
    max_v: float  # m/s
    cap: float  # max_substeps (inf: unbounded)
    tick_ns: int  # the tick period, ns


class LiveStepper:
    """
    The model behind a stream of timed samples; see the module docstring for the rules.

    ``live=False`` switches the live rules off (no gates but the finite check,
    never stale, no step cap, nothing dropped): an offline replay in which
    every sample is a knot.  ``trace`` is called after every single step.
    """

    def __init__(
        self,
        params: ModelParams,
        settings: NodeSettings,
        live: bool = True,
        log: Optional[LogFn] = None,
        trace: Optional[TraceFn] = None,
        backend: Optional[str] = None,
        knots: Optional[str] = None,
        sim_time: bool = False,
    ) -> None:
        self._log = log or (lambda level, message: None)
        mode = settings.stamp_mode
        if sim_time and mode in ('clock', 'source'):
            # DDS source stamps are the writer's system clock, not /clock: time by receipt
            self._log(OK, f'input_stamp {mode} with use_sim_time: sample times are the /clock '
                          'time of their receipt (input_stamp receipt)')
            mode = 'receipt'
        # a late first delivery is told from a clock behind in input mode, where each force
        # is at its sample's time; in timer mode the model follows the node's clock, and a
        # start at the first receipt keeps it there (docs/SAMPLE_CLOCK.md)
        self.times = SampleTimes(mode, settings.input_rate, log=self._log,
                                 wait_first=settings.step_on == 'input')
        knots = knots or ('tick' if mode == 'receipt' else 'sample')
        if knots not in KNOT_MODES:
            raise ValueError(f"knots {knots!r}: expected one of {', '.join(KNOT_MODES)}")
        self.sample_knots = knots == 'sample'
        self.params = params
        self.damper = self._make_damper(params, backend)
        self.counters = StreamCounters()
        self.live = live
        self.input_mode = settings.step_on == 'input'
        self._trace = trace
        self._dt_ns = params.dt_ns  # dt is read-only: one for the stepper's life
        self.update_settings(settings)
        self._pending: Optional[ModelParams] = None
        self._track = self._new_track()
        self.model_ns = 0
        self.v_m = 0.0
        self.anchored = False
        self.stale = False
        self._reset_requested = False
        self.latest: Optional[tuple[int, float]] = None  # (time ns, u_m) of the last accepted
        # timer mode: the latest sample timed in the model's past (a backlog after a stale
        # gap), which the line's end joins (see _accept)
        self._behind: Optional[tuple[int, float]] = None
        # timer mode, samples' own times: the model when the input went stale (see _rewind)
        self._checkpoint: Optional[_Checkpoint] = None
        self.substeps_last = 0
        self._accepted_at_tick = 0
        self._stale_logged_ns: Optional[int] = None
        self._grid: Optional[tuple[int, int, int]] = None  # (origin, index, time) of ticks
        self._joint_index, self._joint_layout = 0, -1  # the joint's place in the last layout
        self._layout_seen = 0  # the reader's number of the layout the place was found in
        self._place = None  # where the joint (the joints of a bank) stand in that layout
        self._taken_ns = 0  # the receipt of the owner's latest sample, held ones included
        self._taken_source_ns: Optional[int] = None  # ... and its source stamp
        self._taken_seq: Optional[int] = None  # ... and its sequence number
        self._anchor_published = False  # timer mode: the first sample's force is out
        self._first_waits: Optional[_FirstWait] = None  # the first sample's force waits
        self._waits_for_second = live and self.sample_knots and mode in ('clock', 'source')

    # -- the model and its input line (a bank of dampers overrides these) -------------
    def _make_damper(self, params: ModelParams, backend: Optional[str]) -> Damper:
        """Return the model the stream drives."""
        return Damper(params, backend=backend)

    def _new_track(self) -> PiecewiseLinearInput:
        """Return an empty input line (the model's kernel, the memory bound)."""
        return PiecewiseLinearInput(keep=TRACK_KEEP, backend=self.damper.backend)

    @staticmethod
    def _repeated(u: float, u_ref: float) -> bool:
        """Return True if ``u`` repeats the previous sample's value."""
        return u == u_ref

    def _too_fast(self, u: float, u_ref: float, span_s: float) -> bool:
        """Return True if going from ``u_ref`` to ``u`` in ``span_s`` beats max_velocity."""
        return abs(u - u_ref) / span_s > self._rules.max_v

    @staticmethod
    def _shift_of(u: float, held: float) -> float:
        """Return the jump from the held value to ``u``, m."""
        return u - held

    @staticmethod
    def _between(u0: float, u1: float, w: float) -> float:
        """Return the value a share ``w`` of the way from ``u0`` to ``u1``, m."""
        return u0 + (u1 - u0) * w

    def _advance(self, n: int) -> float:
        """Step ``n`` times from the model's time along the line; return v_m at the end, m/s."""
        return advance_along(self.damper, self._track, self.model_ns, n, self._dt_ns)[1]

    def _evaluate(self) -> tuple[float, float, float]:
        """Return F_d (2.9) at v_m, N, and the energies E_u, E_l (3.5), J."""
        d = self.damper
        return d.force(self.v_m), d.ledger_u.E, d.ledger_l.E

    @staticmethod
    def _finite(F: float, E_u: float, E_l: float) -> bool:
        """Return True if an output is finite."""
        return math.isfinite(F) and math.isfinite(E_u) and math.isfinite(E_l)

    @staticmethod
    def _clamp(F: float, limit: float) -> tuple[float, int]:
        """Return F_d clamped at ``limit`` (N) and the number of forces clamped (0 or 1)."""
        if abs(F) > limit:
            return math.copysign(limit, F), 1
        return F, 0

    @staticmethod
    def _fmt(u: float) -> str:
        """Return a displacement (or a shift of it) for a log line, m."""
        return f'{u:.6g}'

    def _initial_text(self) -> str:
        """Return the initial sub-piston values a reset restores, for its message."""
        p = self.params
        return (f'u_u0 = {p.u_u0!r} m, v_u0 = {p.v_u0!r} m/s, u_l0 = {p.u_l0!r} m, '
                f'v_l0 = {p.v_l0!r} m/s')

    def _reset_forces(self, u: float) -> tuple[float, float]:
        """Return the force published now and the force of the reset state at ``u``, N."""
        trial = Damper(self.params, u, backend=self.damper.backend)
        return self.damper.force(self.v_m), trial.force(self.v_m)

    # -- settings and parameters ---------------------------------------------------
    def update_settings(self, settings: NodeSettings) -> None:
        """Use new node settings from the next call on (``step_on`` is read-only)."""
        self.settings = settings
        dt_ns = self._dt_ns
        tick_ns = settings.tick_ns
        # the shortest span a velocity check divides by: a tick (knots at ticks) or a step
        self._span_floor_s = (dt_ns if self.sample_knots else tick_ns) * 1e-9
        if self.live:
            timeout_ns = int(settings.input_timeout * 1e9)
            self._rules = _Rules(
                timeout_ns=timeout_ns,
                max_u=settings.max_displacement,
                max_v=settings.max_velocity,
                cap=settings.max_substeps,
                tick_ns=tick_ns,
            )
        else:
            self._rules = _Rules(math.inf, math.inf, math.inf, math.inf, tick_ns)

    def set_params(self, params: ModelParams) -> None:
        """Use new physical parameters from the next tick or sample (or reset) on."""
        self._pending = params

    def _apply_pending(self) -> None:
        if self._pending is not None:
            self._checkpoint = None  # a state of the old parameters
            self.damper.set_params(self._pending)
            self.params, self._pending = self._pending, None

    # -- input ---------------------------------------------------------------------
    def on_message(
        self, u: float, receipt_ns: int, source_ns: Optional[int] = None,
        seq: Optional[int] = None, header_ns: Optional[int] = None,
        now_ns: Optional[int] = None,
    ) -> tuple[Verdict, list[Output]]:
        """
        Take a displacement message: check its value, its writer and its time, then step.

        ``receipt_ns`` is when it arrived (the node's clock), ``source_ns`` and ``seq`` its
        DDS source stamp and publication sequence number, ``header_ns`` its header stamp,
        ``now_ns`` the time it is taken (default: the receipt).  The order of the checks:

        1. the value (finite, within ``max_displacement``): refused at once, before it
           touches the sample clock;
        2. the writer (:class:`~damper_ros.core.stamps.WriterStreams`): another writer than
           the input's owner is refused (``samples_foreign``);
        3. the time (:class:`~damper_ros.core.stamps.SampleTimes`): an impossible stamp is
           refused, a late sample after a silence is held until later ones tell its time;
        4. the samples timed now are taken in order (:meth:`_accept`), each after the
           relabel its timing asks for.

        Returns this message's verdict and every output made (input mode: one per accepted
        sample, held ones included).
        """
        c = self.counters
        c.received += 1
        verdict = self._check_value(u)
        if verdict is not None:
            return verdict, []
        return self._timed(u, receipt_ns, source_ns, seq, header_ns,
                           receipt_ns if now_ns is None else now_ns)

    def _check_value(self, u: float) -> Optional[Verdict]:
        """Return the verdict of a value that is refused (None: it passes), counted."""
        c = self.counters
        if not math.isfinite(u):
            c.rejected_nonfinite += 1
            return Verdict.NONFINITE
        if abs(u) > self._rules.max_u:
            c.rejected_displacement += 1
            return Verdict.DISPLACEMENT
        return None

    def _timed(self, u: float, receipt_ns: int, source_ns: Optional[int], seq: Optional[int],
               header_ns: Optional[int], now_ns: int) -> tuple[Verdict, list[Output]]:
        c, times = self.counters, self.times
        if seq is not None and not 0 <= seq < INT64_END:
            seq = None
        if source_ns is not None and not -INT64_END <= source_ns < INT64_END:
            source_ns = None
        stamp = source_ns if source_ns is not None else receipt_ns
        lost = times.owner(seq, stamp, receipt_ns, self._rules.timeout_ns)
        if lost < 0:
            c.samples_foreign += 1
            return Verdict.FOREIGN, []
        c.samples_lost += lost
        self._taken_ns = receipt_ns  # held or not, the owner's sample keeps the input fresh
        self._taken_source_ns = source_ns
        self._taken_seq = seq
        timing = times.take(receipt_ns, source_ns, seq, header_ns, self.stale_ns, u)
        c.resyncs = times.resyncs
        if timing.code == 'stamp':
            c.rejected_stamp += 1
            return Verdict.STAMP, []
        if timing.code == 'held':
            c.samples_held += 1
        if timing.shift_ns:
            self.shift_time(timing.shift_ns)
        verdict, outs = Verdict.HELD, []
        if self._first_waits is not None:
            first = self._after_first(u, timing, receipt_ns, source_ns, seq)
            if first is not None:
                outs.append(first)
        for rel in timing.releases:
            v, out = self._release(rel)
            if rel.payload is u and rel is timing.releases[-1] and timing.code != 'held':
                verdict = v
            if out is not None:
                outs.append(out)
        return verdict, outs

    def _after_first(self, u, timing, receipt_ns: int, source_ns: Optional[int],
                     seq: Optional[int]) -> Optional[Output]:
        """
        Take a sample while the first one's force waits; answer it once the clock can tell.

        Released at once, the sample is stepped to and its force is the first out (it ends
        the wait as it is accepted).  Held (the young clock waits for its line), it is
        counted, the first of them kept with its stamps, and the first sample is answered
        (:meth:`_answer_first`) when the clock holds ``FIRST_LEAST`` samples.
        """
        if any(rel.payload is u for rel in timing.releases):
            return None
        wait = self._first_waits
        wait.taken += 1
        if wait.u_second is None:
            wait.u_second = u
        wait.observe(seq, (receipt_ns, source_ns))
        if wait.taken < FIRST_LEAST or wait.catching_up():
            return None  # a catch-up run: its end tells the period (within FIRST_WAIT_NS)
        return self._answer_first()

    def _answer_first(self) -> Optional[Output]:
        """
        Answer the first sample: the model's force just after it (:class:`_FirstWait`).

        Published at once in input mode, by the ticks in timer mode; at rest if no sample
        came after it.
        """
        wait, self._first_waits = self._first_waits, None
        if wait.u_second is not None:
            period = (self.times.period_ns or 0) if wait.taken >= FIRST_LEAST else 0
            span, u2 = max(period, wait.bound_ns), wait.u_second
            if span > 0:
                self.v_m = self._first_velocity(wait.u, u2, span * 1e-9)
        return self._output() if self.input_mode else None

    def _first_velocity(self, u0: float, u1: float, span_s: float) -> float:
        """Return v_m from ``u0`` to ``u1`` in ``span_s`` (m/s): 0 beyond max_velocity."""
        v = (u1 - u0) / span_s
        return 0.0 if self._rules.max_v and abs(v) > self._rules.max_v else v

    def _first_due(self, now_ns: int) -> bool:
        """Return True if the first sample's force waits, and has waited ``FIRST_WAIT_NS``."""
        wait = self._first_waits
        return wait is not None and now_ns - wait.stamps[0] > FIRST_WAIT_NS

    def _first_waiting(self, now_ns: int) -> bool:
        """Timer mode: return True while the first sample's force waits; answer it when due."""
        if not self._first_due(now_ns):
            return True
        self._answer_first()  # the ticks publish it
        return False

    def _release(self, rel) -> tuple[Verdict, Optional[Output]]:
        """Take a timed sample: relabel the time axis as its timing asks, then accept it."""
        if rel.shift_ns:
            self.shift_time(rel.shift_ns)
        return self._accept(rel.t_ns, rel.payload, stamped=True)

    def poll(self, now_ns: int) -> list[Output]:
        """Time the held samples that no later sample has decided by ``now_ns``; step them."""
        outs = []
        if self.input_mode and self._first_due(now_ns):
            out = self._answer_first()
            if out is not None:
                outs.append(out)
        releases = self.times.poll(now_ns, self.stale_ns)
        self.counters.resyncs = self.times.resyncs
        for rel in releases:
            out = self._release(rel)[1]
            if out is not None:
                outs.append(out)
        return outs

    def shift_time(self, shift_ns: int) -> None:
        """
        Relabel every time the model holds by ``shift_ns`` (the state is not touched).

        The sample clock asks for it when its line moves: the samples keep the clock's
        spacing (no velocity impulse) and take the corrected times.
        """
        if not self.anchored:
            return
        self.model_ns += shift_ns
        self._track.shift(shift_ns)
        if self._checkpoint is not None:
            self._checkpoint.shift(shift_ns)
        if self.latest is not None:
            self.latest = (self.latest[0] + shift_ns, self.latest[1])
        if self._first_waits is not None:
            self._first_waits.t_ns += shift_ns
        self.counters.time_shifts += 1

    @property
    def stale_ns(self) -> float:
        """Return the stale bound in use: input_timeout, or three of the publisher's periods."""
        return self.times.stale_ns(self._rules.timeout_ns)

    def on_joint_state(
        self, names, positions, header_ns: int, receipt_ns: int,
        source_ns: Optional[int] = None, seq: Optional[int] = None,
        now_ns: Optional[int] = None, nanosec: int = 0, layout: int = 0,
    ) -> tuple[Verdict, list[Output]]:
        """
        Take a sensor_msgs/JointState: ``position`` of ``joint_name`` sampled at ``header_ns``.

        A message without the joint (``joint_name`` '': with more or fewer than one entry),
        with the joint twice, with ``name`` and ``position`` of different lengths, or with a
        zero or invalid stamp (``nanosec`` >= 1e9) is rejected and counted
        (``rejected_message``).  A layout (the number of entries) is searched in full when it
        first comes, duplicates included; the joint's index is then kept for the next messages
        of that layout, so a message of many joints costs one comparison (a duplicate that
        appears later in a layout of the same length is not looked for).  ``layout``: the
        in-place reader's number of the message's ``name`` block (0: unknown); a message of
        the layout last found costs no comparison.
        """
        place, verdict = None, None
        if len(names) != len(positions):
            verdict = Verdict.MISMATCH
        elif layout and layout == self._layout_seen:
            place = self._place  # byte for byte the names the place was found in
        else:
            place, verdict = self._find_place(names)
            self._place, self._layout_seen = place, (layout if verdict is None else 0)
        if verdict is None and (header_ns == 0 or nanosec >= 1_000_000_000
                                or not -INT64_END <= header_ns < INT64_END):
            verdict = Verdict.NO_STAMP
        if verdict is not None:
            c = self.counters
            c.received += 1
            c.rejected_message += 1
            return verdict, []
        return self.on_message(self._value_at(positions, place), receipt_ns, source_ns, seq,
                               header_ns, now_ns)

    def _find_place(self, names) -> tuple[int, Optional[Verdict]]:
        """Return ``joint_name``'s index in ``names`` (or the verdict that rejects them)."""
        joint, n = self.settings.joint_name, len(names)
        if not joint:
            return (0, None) if n == 1 else (0, Verdict.NO_JOINT)
        i = self._joint_index
        if i < n and names[i] == joint and self._joint_layout == n:
            return i, None
        return self._find_joint(names, joint)

    @staticmethod
    def _value_at(positions, place: int) -> float:
        """Return u_m of a message: the position at the joint's place, m."""
        return float(positions[place])

    def _find_joint(self, names, joint: str) -> tuple[int, Optional[Verdict]]:
        """Return the joint's index in a new layout (or the verdict that rejects it)."""
        hits = [k for k, name in enumerate(names) if name == joint]
        if not hits:
            return 0, Verdict.NO_JOINT
        if len(hits) > 1:
            return 0, Verdict.DUPLICATE_JOINT
        self._joint_index, self._joint_layout = hits[0], len(names)
        return hits[0], None

    def on_sample(self, t_ns: int, u: float) -> tuple[Verdict, Optional[Output]]:
        """
        Accept or reject the sample ``u`` (m) taken at ``t_ns`` (already timed).

        Return the verdict and, in input mode, the output of the step to the
        sample (None in timer mode, for a rejected sample, or a suppressed output).
        """
        self.counters.received += 1
        verdict = self._check_value(u)
        if verdict is not None:
            return verdict, None
        return self._accept(t_ns, u)

    def _accept(self, t_ns: int, u: float,
                stamped: bool = False) -> tuple[Verdict, Optional[Output]]:
        """
        Order and speed checks of a timed sample, then its knot or its step.

        ``stamped``: timed by the policy from its stamps (not handed in timed, as
        :meth:`on_sample` does): a first sample so timed waits for the second
        (``FIRST_WAIT_NS``).
        """
        c, r = self.counters, self._rules
        previous = self.latest
        stale_ns = self.stale_ns
        if self.sample_knots and previous is not None and t_ns <= previous[0]:
            if t_ns >= previous[0] - stale_ns:
                c.rejected_order += 1
                return Verdict.ORDER, None
            # the source's timeline went back (a bag loop, a restarted rig): start again
            c.clock_jumps += 1
            self._log(WARN, 'sample times went backwards: model re-anchored at the new sample')
            self._reset_requested, previous = True, None
        if previous is not None:
            t_ref, u_ref = previous
            gap_ns = t_ns - t_ref
            # implied speed against the last accepted sample, over at least one tick (with
            # knots at ticks, samples between two ticks are collapsed) or one step; not checked
            # across a stale gap
            span = max(gap_ns * 1e-9, self._span_floor_s)
            if r.max_v and gap_ns <= stale_ns and self._too_fast(u, u_ref, span):
                c.rejected_velocity += 1
                return Verdict.VELOCITY, None
            if self._repeated(u, u_ref):
                c.duplicates += 1  # a repeated value: harmless (a held sensor), counted
        c.accepted += 1
        self.latest = (t_ns, u)
        if previous is None and stamped and self._waits_for_second:
            # its force waits
            self._first_waits = _FirstWait(t_ns, u, (self._taken_ns, self._taken_source_ns),
                                           self._taken_seq)
        elif self._first_waits is not None and previous is not None:
            self._first_waits = None  # the second sample, stepped to: its force is the first
        if self.input_mode:
            return Verdict.ACCEPTED, self._step_on_input(t_ns, u, previous)
        if self.sample_knots and not self.anchored:
            self._anchor(t_ns, u)  # at the first sample: the samples after it are knots
        elif self.sample_knots and self.stale and self._checkpoint is not None:
            self._checkpoint.add(t_ns, u)  # a stalled writer's backlog (see _rewind)
        elif self.sample_knots and not self.stale and not self._reset_requested:
            if t_ns > self._track.last[0]:
                if self._behind is not None:
                    self._join_behind(t_ns, u)
                self._track.push(t_ns, u)  # a knot at the sample's own time
            else:
                self._behind = (t_ns, u)  # before the line's end: the model stepped past it
        return Verdict.ACCEPTED, None

    def _hold(self, now_ns: int, u: float) -> None:
        """
        While stale: the line holds the latest value to ``now_ns``.

        A sample accepted meanwhile that is itself older than the stale bound (a backlog a
        stalled publisher sends) changes that value: the model is translated by the change
        (no velocity impulse) and the line restarts at it, as when input resumes; joined
        by a segment, the change would be a motion within one tick.
        """
        t_end, held = self._track.last
        if now_ns <= t_end:
            return
        if self._repeated(u, held):
            self._track.push(now_ns, u)
        else:
            self._translate_to(u, now_ns)

    def _join_behind(self, t_ns: int, u: float) -> None:
        """
        Move the line's end onto the samples' own line if samples came from behind it.

        After a stale gap the line restarts at the model's time (:meth:`_reanchor`); the
        backlog that follows is timed in the model's past (the publisher stalled, then sent
        what it had sampled).  The first sample beyond the line's end would otherwise join
        the held value across a fraction of its interval: the motion of the whole stall in
        microseconds, a velocity impulse (forces of hundreds of times the model's).  The end
        is moved, with the model translated by as much (no impulse), to where the segment
        from the latest sample behind it to this one passes the end's time, so the model
        goes on at the samples' own velocity.
        """
        behind, self._behind = self._behind, None
        t_end, u_end = self._track.last
        if behind[0] >= t_end or self.model_ns < t_end:
            return
        t_b, u_b = behind
        u_join = self._between(u_b, u, (t_end - t_b) / (t_ns - t_b))
        shift = self._shift_of(u_join, u_end)
        self.damper.translate(shift)
        self._track.push(t_end, u_join)  # the same time: the end's value replaced
        self.counters.reanchors += 1
        self._log(OK, f'input caught up: model translated by {self._fmt(shift)} m onto the '
                      'samples sent after a stall (no velocity impulse)')

    # -- stepping --------------------------------------------------------------------
    def on_tick(self, now_ns: int) -> list[Output]:
        """
        Advance the model along the input line towards ``now_ns``; return the tick's outputs.

        One output per tick period since the previous tick (:meth:`_ticks_due`): a timer
        that woke too late for some periods still gives one force for each, at model times
        spread evenly over the stretch stepped.  None before the first sample, or when an
        output is suppressed.
        """
        c = self.counters
        c.ticks += 1
        due = self._ticks_due(now_ns)
        if self.latest is None:
            return []  # waiting for the first sample
        self._apply_pending()
        new = c.accepted - self._accepted_at_tick  # input/tick alignment, for diagnostics
        self._accepted_at_tick = c.accepted
        if new == 0:
            c.ticks_without_sample += 1
        elif new > 1:
            c.ticks_with_several += 1
        t_sample, u = self.latest  # while stale this is the held value
        if self._first_waits is not None and self._first_waiting(now_ns):
            c.ticks_waiting += 1  # the first sample's force waits for the samples after it
            return []
        if self.sample_knots and self.times.alone:
            # the young clock has its first sample alone: its force is published once, and
            # the ticks wait for a second sample's line
            if self._anchor_published:
                c.ticks_waiting += 1
                return []
            self._anchor_published = True
        stale = now_ns - self._fresh_ns(t_sample) > self.stale_ns
        if stale:
            self._stale(now_ns, t_sample, u)
        elif self.stale and self.anchored and not self._rewind():
            # the model stepped on with u_m held; the line restarts where the model is
            self._reanchor(u, at_ns=max(self.model_ns, t_sample) if self.sample_knots else None)
        self.stale = stale
        if self._restart_if_needed(now_ns, u, at_ns=t_sample if self.sample_knots else None):
            out = self._output()
            return [out] if out is not None else []
        if stale and self.anchored:
            self._hold(now_ns, u)
            target = now_ns
        elif stale or (new and not self.sample_knots):
            self._track.push(now_ns, u)
            target = now_ns
        else:
            target = self._track.last[0]  # the latest sample (sample knots) or the last knot
        outs = []
        start = self.model_ns
        held = stale and self.anchored  # u_m held: the line to now is the hold's
        for j in range(1, due + 1):
            self._advance_to(start + (target - start) * j // due, carry=True, held=held)
            out = self._output()
            if out is not None:
                outs.append(out)
        return outs

    def _fresh_ns(self, t_sample: int) -> int:
        """
        Return the time the input was last known fresh: the latest accepted sample's time.

        While the sample clock is young it holds its samples (they wait for its line), and
        those keep the input fresh too: at 10 Hz the young clock holds for longer than the
        default input_timeout.
        """
        return max(t_sample, self._taken_ns) if self.times.young else t_sample

    def _ticks_due(self, now_ns: int) -> int:
        """
        Return the tick periods since the previous tick (1 on time; more after a late wake).

        The tick grid is the earliest wake seen, so a wake that lags it by 0.9 of a
        period or more counts the periods it missed (rclpy's timer skips them); after more
        than ``TICK_CATCHUP`` periods the grid restarts and the missed ones are counted in
        ``ticks_skipped`` instead.
        """
        P = self._rules.tick_ns
        grid = self._grid
        if grid is None or now_ns < grid[2]:  # the first tick, or the clock went back
            self._grid = (now_ns, 0, now_ns)
            return 1
        origin, index, _ = grid
        if now_ns < origin + (index + 1) * P:
            origin = now_ns - (index + 1) * P  # an earlier wake than any before: the grid
        k = (now_ns - origin + P // 10) // P
        due = k - index
        if due > TICK_CATCHUP:
            self.counters.ticks_skipped += due - 1
            self._grid = (now_ns, 0, now_ns)
            return 1
        self.counters.ticks_caught_up += due - 1
        self._grid = (origin, k, now_ns)
        return due

    def _step_on_input(
        self, now_ns: int, u: float, previous: Optional[tuple[int, float]]
    ) -> Optional[Output]:
        """``step_on: input``: step the model to this sample (no backlog is ever carried)."""
        self.counters.ticks += 1
        self._apply_pending()
        restarted = self._restart_if_needed(now_ns, u)
        if (
            not restarted
            and previous is not None
            and now_ns - previous[0] > self.stale_ns
        ):
            self._reanchor(u, at_ns=now_ns)  # resumed after a stale gap: translate, no impulse
            self.model_ns = now_ns
            self.v_m = 0.0
        elif not restarted:
            self._track.push(now_ns, u)
            self._advance_to(now_ns, carry=False)
        self.stale = False
        return self._output() if self._first_waits is None else None

    def _rewind(self) -> bool:
        """
        Step a stalled writer's backlog from the model as it was when the input went stale.

        The held stretch's forces are out (WARN, stale); the samples that come after it,
        each timed at its own instant, are the input of that stretch.  So the model returns
        to its state when the input went stale and steps through them to the latest (one
        call, at most ``REWIND_SPAN_NS`` of steps): from here on each force is the model's
        on the true samples, where a translation of the held model would carry the held
        stretch's state on (sub-pistons relaxed while the rod moved: forces off the model's
        for tens of ms).  The next output's model time is the latest sample's, which can lie
        before the last held output's.  Return False (nothing done) without such a backlog:
        none came, it outgrew its bounds, or it has a gap beyond the stale bound (the writer
        paused, and nothing knows the pause's motion).
        """
        cp, self._checkpoint = self._checkpoint, None
        if cp is None or cp.full or not cp.samples:
            return False
        line, t_end = cp.track, cp.samples[-1][0]
        for t_ns, u in cp.samples:
            line.push(t_ns, u)
        if not line.covers(cp.model_ns, t_end, self.stale_ns):
            return False
        self.damper.restore(cp.state)
        self.model_ns, self.v_m, self._track, self._behind = cp.model_ns, cp.v_m, line, None
        span_ns = t_end - cp.model_ns
        self._step(span_ns // self._dt_ns)
        self.counters.rewinds += 1
        self._log(OK, f'input resumed: the {len(cp.samples)} samples a stalled writer sent '
                      f'after {span_ns * 1e-9:.3g} s stepped from the model before the stall')
        return True

    def _stale(self, now_ns: int, t_sample: int, u: float) -> None:
        """Count a new stale stretch and keep the model for its rewind (a tick found it stale)."""
        if not self.stale:
            self.counters.stale_episodes += 1
            if self.anchored and self.sample_knots:
                self._checkpoint = _Checkpoint(self.model_ns, self.v_m, self.damper.snapshot(),
                                               self._track.copy())
        self._log_stale(now_ns, t_sample, u)

    def _log_stale(self, now_ns: int, t_sample: int, u: float) -> None:
        if (
            self.stale
            and self._stale_logged_ns is not None
            and now_ns - self._stale_logged_ns <= STALE_LOG_NS
        ):
            return
        self._stale_logged_ns = now_ns
        self._log(
            WARN,
            f'input stale for {(now_ns - t_sample) * 1e-9:.3g} s (> the stale bound, '
            f'{self.stale_ns * 1e-9:.3g} s): holding u_m = {self._fmt(u)} m',
        )

    def _anchor(self, now_ns: int, u: float) -> None:
        """(Re)start the model at rest relative to ``u``, at time ``now_ns``."""
        self.damper.reset(u)
        self._track = self._new_track()
        self._track.push(now_ns, u)
        self._behind = self._checkpoint = None
        self.model_ns = now_ns
        self.v_m = 0.0
        self.anchored = True

    def _restart_if_needed(self, now_ns: int, u: float, at_ns: Optional[int] = None) -> bool:
        """Anchor (at ``at_ns``, else now) first, after a reset, or if the clock went back."""
        if self.anchored and not self._reset_requested and now_ns >= self.model_ns:
            return False
        if self.anchored and not self._reset_requested:
            self.counters.clock_jumps += 1
            self._log(WARN, 'clock went backwards: model re-anchored at the latest sample')
        self._reset_requested = False
        self._anchor(now_ns if at_ns is None else at_ns, u)
        return True

    def _reanchor(self, u: float, at_ns: Optional[int] = None) -> None:
        """
        Translate the model by the jump when samples resume after a stale gap (no impulse).

        The displacement during the gap is unknown; it is taken as a slow motion
        that the sub-pistons followed, so their relative positions and velocities
        are kept (:meth:`Damper.translate`) and the input line restarts at the new
        value, from ``at_ns`` (default: the last knot).
        """
        shift = self._translate_to(u, at_ns)
        self._log(OK, f'input resumed: model translated by {self._fmt(shift)} m '
                      '(no velocity impulse)')

    def _translate_to(self, u: float, at_ns: Optional[int] = None) -> float:
        """Translate the model to ``u`` and restart the line there (default: at its end)."""
        t_last, held = self._track.last
        shift = self._shift_of(u, held)
        self.damper.translate(shift)
        self._track = self._new_track()
        self._track.push(t_last if at_ns is None else at_ns, u)
        self._behind = None
        self.counters.reanchors += 1
        return shift

    def _advance_to(self, target_ns: int, carry: bool, held: bool = False) -> None:
        """
        Step along the input line towards ``target_ns``, at most ``max_substeps`` steps.

        A call that needs more is an overrun.  With ``carry`` (timer mode) the
        rest is carried unless the lag exceeds ``input_timeout + max_substeps dt``;
        a backlog that samples hold throughout (the node stalled while the input
        went on, its samples taken after the stall) is stepped through instead,
        that many steps a call, so every force stays the model's on the samples;
        so is a stretch where u_m is ``held`` (stale input), up to ``REWIND_SPAN_NS``:
        the tick that finds the input stale has the whole stale bound to step, and one
        late by more than ``max_substeps dt`` would otherwise drop it, the sub-pistons'
        relaxation with it (the hold is a defined input, not a lag); without ``carry``
        (input mode) everything beyond the cap is dropped at once, so each output is at
        its sample's time.  A drop skips the start of the stretch
        by a translation, which keeps gaps, velocities and F_d (no force jump).
        The remainder below one ``dt`` carries to the next call.
        """
        c, r, dt_ns = self.counters, self._rules, self._dt_ns
        # input mode steps a whole sample interval up to the stale bound: a slow publisher's
        # interval (10 Hz: 1000 steps of 0.1 ms) is no overrun
        cap = r.cap if carry else max(r.cap, self.stale_ns // dt_ns)
        behind = (target_ns - self.model_ns) // dt_ns
        if behind > cap:
            c.overruns += 1
            carry_limit = (self.stale_ns + r.cap * dt_ns) // dt_ns  # the stale bound's steps
            limit = carry_limit if carry else cap  # beyond it the backlog is not carried
            held = held and behind * dt_ns <= REWIND_SPAN_NS  # a longer hold: translated
            if behind > limit and carry and (held or self._track.covers(
                    self.model_ns, target_ns, self.stale_ns)):
                # the node stalled, not the input: the samples (or the hold) make the whole
                # backlog, which is stepped through (the stale bound's steps a call) and
                # never dropped
                cap = carry_limit
            elif behind > limit:
                skip = behind - cap
                t_new = self.model_ns + skip * dt_ns
                self.damper.translate(self._track.value(t_new) - self.damper.u_m)
                self.model_ns = t_new
                c.dropped_steps += skip
                behind = cap
        n = int(max(0, min(behind, cap)))  # 0 when the target is less than one dt ahead
        self._step(n)
        self.substeps_last = n

    def _step(self, n: int) -> None:
        """Step ``n`` times along the line from the model's time (``trace`` after each)."""
        if n <= 0:
            return
        dt_ns = self._dt_ns
        if self._trace is None:
            self.v_m = self._advance(n)
            self.model_ns += n * dt_ns
        else:
            for _ in range(n):
                rep, self.v_m = advance_along(self.damper, self._track, self.model_ns, 1, dt_ns)
                self.model_ns += dt_ns
                self._trace(self.model_ns, self.v_m, rep)
        self._track.trim(self.model_ns)
        self.counters.steps += n

    def _output(self) -> Optional[Output]:
        F, E_u, E_l = self._evaluate()
        if not self._finite(F, E_u, E_l):
            # never expected (the core keeps every state finite); defined anyway
            self.counters.model_faults += 1
            self._log(ERROR, 'non-finite model output: nothing published, model re-anchored')
            self._reset_requested = True
            return None
        limit = self.settings.max_force
        if limit:  # the rig's safety limit (0: off)
            F, clamped = self._clamp(F, limit)
            self.counters.forces_clamped += clamped
        self.counters.published += 1
        return Output(self.model_ns, F, E_u, E_l)

    # -- reset and health ------------------------------------------------------------
    def reset(self, now_ns: int) -> tuple[bool, str]:
        """
        Restore the initial state at the latest sample, unless that would step the force.

        The initial state (the sub-pistons at their initial values relative to u_m) gives
        its own force at the current velocity; while the rod moves, or the sub-pistons have
        not yet relaxed, that differs from the force being published, and a rig's actuator
        would follow the step.  So the reset is refused when the step exceeds
        ``RESET_FORCE_STEP_N``, with the step and the reason; the state is untouched.
        Return (done, the message for the caller).
        """
        self._apply_pending()
        if self.latest is None:
            return True, 'nothing to reset: no displacement received yet'
        t_latest, u = self.latest
        now_F, reset_F = self._reset_forces(u)
        if abs(reset_F - now_F) > RESET_FORCE_STEP_N:
            return False, (
                f'reset refused: it would step the force from {now_F:.4g} N to {reset_F:.4g} N '
                f'(v_m = {self._fmt(self.v_m)} m/s); a rig follows that as a jolt. Reset when '
                f'the rod is '
                f"still and the force within {RESET_FORCE_STEP_N:g} N of the reset state's")
        self._anchor(t_latest if self.sample_knots else now_ns, u)
        message = (
            f'reset: sub-pistons to their initial values ({self._initial_text()}) relative to '
            f'u_m = {self._fmt(u)} m; model time, energy ledgers, projection and lock counters '
            'cleared; input statistics kept'
        )
        self._log(OK, message)
        return True, message

    def lag_ns(self, now_ns: int) -> Optional[int]:
        """Return how far the model's time is behind ``now_ns``, ns (None before the start)."""
        return now_ns - self.model_ns if self.anchored else None

    def health(self, now_ns: int, period: StreamCounters) -> Health:
        """Return level, state and reasons at ``now_ns``; ``period``: the last period's counts."""
        level, msgs = OK, []
        if self.latest is None:
            return Health(WARN, 'waiting', ['waiting for the first sample'])
        age_ns = now_ns - self._fresh_ns(self.latest[0])
        if self.stale or age_ns > self.stale_ns:
            level, state = WARN, 'stale'
            msgs.append(f'input stale: no sample for {age_ns * 1e-9:.3g} s, u_m held')
        else:
            state = 'running'
            if period.stale_episodes:  # a gap that ended within the period: said all the same
                level = WARN
                msgs.append(f'input went stale in the last period ({period.stale_episodes}x;'
                            ' u_m held meanwhile)')
        if period.rejected:
            level = max(level, WARN)
            msgs.append(f'{period.rejected} samples rejected')
        if period.samples_lost:
            level = max(level, WARN)
            msgs.append(f'{period.samples_lost} samples lost (gaps in the publication sequence)')
        stamps = self.times.state()
        if stamps.state == 'source':
            level = max(level, WARN)
            msgs.append('input_stamp clock: the stamps fit no clock; timed by their source stamps')
        elif stamps.state == 'mapped':
            level = max(level, WARN)
            msgs.append(f'input_stamp {stamps.mode}: the stamps are another clock, mapped onto '
                        f'the node clock ({stamps.offset_ns * 1e-6:+.3f} ms)')
        if period.resyncs:
            level = max(level, WARN)
            msgs.append(f'{period.resyncs} re-synchronisations of the sample times '
                        f'({stamps.last_transition})')
        if period.samples_foreign:
            level = ERROR
            msgs.append(f'{period.samples_foreign} samples refused from another writer than the '
                        f"input's owner (writer #{self.times.foreign_writer}; owner: writer "
                        f'#{self.times.writers.owner.number})')
        if period.dropped_steps:
            level = max(level, WARN)
            msgs.append(
                f'{period.dropped_steps} model steps dropped (the node fell behind by '
                'more than input_timeout + max_substeps dt)'
            )
        lag = self.lag_ns(now_ns)
        if lag is not None and lag > self._rules.cap * self._dt_ns:
            level = max(level, WARN)
            msgs.append(f'model {lag * 1e-6:.3g} ms behind the clock (late input, or catching up)')
        if self.anchored and self.damper.locked:
            level = ERROR
            msgs.append('hydraulic lock: both channels closed, C_m held at C_m_max')
        if period.model_faults:
            level = ERROR
            msgs.append('non-finite model output suppressed')
        if period.forces_clamped:
            level = ERROR
            msgs.append(f'{period.forces_clamped} forces clamped at max_force = '
                        f'{self.settings.max_force:g} N')
        return Health(level, state, msgs)

    def projections(self) -> dict[str, int]:
        """Projection counts since the last anchor, by side and bound."""
        pc = self.damper.proj_counts
        return {
            'proj_upper_closed': pc[('u', PROJ_CLOSED)],
            'proj_upper_open': pc[('u', PROJ_OPEN)],
            'proj_lower_closed': pc[('l', PROJ_CLOSED)],
            'proj_lower_open': pc[('l', PROJ_OPEN)],
        }
