"""Monte-Carlo evaluation of slip detectors and friction estimators.

Definitions (per run, on the sensor clock):

- a slip event is a maximal interval in which the truth has a sliding wheel; its
  slip speed is the largest |slip velocity| over the contact rows; t_5 is the first
  sample of the event at which it reaches 5 cm/s (``fast``: events that reach it);
- the alarm is on while the detector's largest per-wheel P(slides) exceeds the
  threshold (the baseline's is its chosen mode: 1 if it slides, else 0);
- an event is detected at the first alarm sample in [t_on - lead, t_off + grace]
  (lead 0.02 s: a sample's truth mode is that of the interval it falls in);
  delay = max(0, t_detect - t_on); delay_5 = t_detect - t_5 (negative: detected
  before the slip reached 5 cm/s); an event without such an alarm is missed;
- a false alarm is an alarm episode (maximal run of alarm samples) that does not
  overlap any event widened to [t_on - lead, t_off + grace], grace = 0.1 s; the rate
  is per hour of rolling (samples without a sliding wheel);
- friction after detection: for events lasting at least 0.5 s, the error of the
  estimate 0.5 s after the onset (for the friction parameters of the sliding
  wheels), and the RMS error over the event's samples after detection;
- consistency: 2 sigma coverage of mu (all samples, sliding samples, rolling
  samples) and of each velocity and bias state; NEES of (velocities, biases,
  friction) with the combined covariance; NIS of the most probable mode's innovation
  (its mean divided by the number of sensor values is 1 for a consistent filter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..base.errors import InputError

LEAD = 0.02
GRACE = 0.1
FAST = 0.05          # m/s: the slip speed of the delay target
MU_AFTER = 0.5       # s: when the friction error is read after an onset


@dataclass
class Event:
    t_on: float
    t_off: float
    peak: float
    t_fast: float | None
    t_detect: float | None = None
    mu_error_05: float | None = None  # |error| 0.5 s after the onset (events >= 0.5 s)
    mu_sq_after: float = 0.0          # sum of squared errors after detection
    n_after: int = 0

    @property
    def detected(self) -> bool:
        return self.t_detect is not None

    @property
    def delay(self) -> float | None:
        return None if self.t_detect is None else max(0.0, self.t_detect - self.t_on)

    @property
    def delay_fast(self) -> float | None:
        if self.t_detect is None or self.t_fast is None:
            return None
        return self.t_detect - self.t_fast


@dataclass
class RunMetrics:
    name: str
    family: str
    events: list
    false_alarms: int
    rolling_time: float
    alarm_rolling_samples: int
    rolling_samples: int
    cover_mu: tuple          # (covered, total) over all samples
    cover_mu_slide: tuple
    cover_mu_roll: tuple
    cover_state: dict        # label -> (covered, total)
    nees: float              # sum over samples
    nees_n: int
    nees_dim: int
    nis: float
    nis_n: int
    ny: int
    mu_sq: float = 0.0       # squared mu error over sliding samples after their event's detection
    mu_n: int = 0
    extra: dict = field(default_factory=dict)


def intervals(flag: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) sample indices of the runs of True."""
    f = np.asarray(flag, dtype=bool).astype(int)
    edges = np.diff(np.r_[0, f, 0])
    return list(zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1))


def truth_events(t, sliding, slip_speed) -> list[Event]:
    out = []
    for a, b in intervals(sliding):
        sp = slip_speed[a:b + 1]
        fast = np.nonzero(sp >= FAST)[0]
        out.append(Event(t[a], t[b], float(sp.max()), float(t[a + fast[0]]) if len(fast) else None))
    return out


def detection(t, events: list[Event], alarm: np.ndarray) -> tuple[list[Event], int, int]:
    """Fill t_detect of each event; returns (events, false alarms, alarm samples while rolling
    outside the widened events)."""
    windows = [(e.t_on - LEAD, e.t_off + GRACE) for e in events]
    for e, (a, b) in zip(events, windows):
        hit = np.nonzero(alarm & (t >= a - 1e-9) & (t <= b + 1e-9))[0]
        e.t_detect = float(t[hit[0]]) if len(hit) else None
    n_false = 0
    inside = np.zeros(len(t), dtype=bool)
    for a, b in windows:
        inside |= (t >= a - 1e-9) & (t <= b + 1e-9)
    for a, b in intervals(alarm):
        if not inside[a:b + 1].any():
            n_false += 1
    return events, n_false, int((alarm & ~inside).sum())


def evaluate_run(truth, t, p_slide_max: np.ndarray, threshold: float, mu_est=None, mu_std=None,
                 states=None, nis=None, ny: int = 5) -> RunMetrics:
    """Metrics of one run.  p_slide_max (N,): the detector's P(a wheel slides) (or 0/1);
    mu_est, mu_std (N, n_f): friction estimates; states: dict label -> (estimate, std,
    truth) arrays for coverage, with "nees": (errors (N, d), covariances (N, d, d));
    nis (N,): the NIS per sample."""
    sc = truth.scenario
    sliding = truth.sliding
    speed = np.abs(truth.slip).max(axis=1)
    if len(t) != len(truth.t) or np.any(np.abs(t - truth.t) > 1e-9):
        raise InputError("the estimate and the truth must be on the same clock")
    alarm = np.asarray(p_slide_max) > threshold
    events, n_false, n_alarm_roll = detection(t, truth_events(t, sliding, speed), alarm)
    dt = float(np.median(np.diff(t)))
    rolling = ~sliding
    m = RunMetrics(sc.name, sc.family, events, n_false, float(rolling.sum() * dt), n_alarm_roll,
                   int(rolling.sum()), (0, 0), (0, 0), (0, 0), {}, 0.0, 0, 0, 0.0, 0, ny)
    if mu_est is not None:
        err = np.abs(np.atleast_2d(np.asarray(mu_est).T).T - truth.mu)
        ok = err <= 2 * np.atleast_2d(np.asarray(mu_std).T).T
        slid = getattr(truth, "friction_sliding", None)
        slid = np.asarray(slid) if slid is not None else np.repeat(sliding[:, None], truth.mu.shape[1], axis=1)
        # coverage per (sample, friction parameter); "while sliding": the parameters of sliding wheels
        m.cover_mu = (int(ok.sum()), ok.size)
        m.cover_mu_slide = (int(ok[slid].sum()), int(slid.sum()))
        m.cover_mu_roll = (int(ok[~slid].sum()), int((~slid).sum()))
        # the error of an event: over the friction parameters of its sliding wheels
        aerr = np.where(slid, err, 0.0).max(axis=1)
        for e in events:
            k_on = int(np.searchsorted(t, e.t_on - 1e-9))
            k_off = int(np.searchsorted(t, e.t_off + 1e-9))
            if e.t_off - e.t_on >= MU_AFTER - 1e-9:
                k = int(np.searchsorted(t, e.t_on + MU_AFTER - 1e-9))
                e.mu_error_05 = float(aerr[k])
            if e.t_detect is not None:  # (e.detected)
                k_d = max(k_on, int(np.searchsorted(t, e.t_detect - 1e-9)))
                seg = aerr[k_d:k_off]
                e.mu_sq_after, e.n_after = float((seg ** 2).sum()), len(seg)
                m.mu_sq += e.mu_sq_after
                m.mu_n += e.n_after
    for lab, val in (states or {}).items():
        if lab == "nees":
            continue
        est, sd, tru = val
        ok = np.abs(np.asarray(est) - np.asarray(tru)) <= 2 * np.asarray(sd)
        m.cover_state[lab] = (int(ok[1:].sum()), len(ok) - 1)
    if states and "nees" in states:
        e, P = states["nees"]
        e, P = e[1:], P[1:]
        try:
            v = np.linalg.solve(P, e[..., None])[..., 0]
            q = np.einsum("ni,ni->n", e, v)
            q = q[np.isfinite(q)]
            m.nees, m.nees_n, m.nees_dim = float(q.sum()), len(q), e.shape[1]
        except np.linalg.LinAlgError:
            pass
    if nis is not None:
        v = np.asarray(nis)[1:]
        v = v[np.isfinite(v)]
        m.nis, m.nis_n = float(v.sum()), len(v)
    return m


def _pct(a, q):
    return float(np.percentile(a, q)) if len(a) else float("nan")


def poisson_upper(k: int, conf: float = 0.95) -> float:
    """One-sided upper confidence limit of a Poisson mean after k counts (chi-square form)."""
    from math import isfinite

    # Wilson-Hilferty approximation of the chi-square quantile with 2(k+1) degrees of freedom
    from statistics import NormalDist
    z = NormalDist().inv_cdf(conf)
    nu = 2 * (k + 1)
    q = nu * (1 - 2 / (9 * nu) + z * math.sqrt(2 / (9 * nu))) ** 3
    return q / 2 if isfinite(q) else float("inf")


def summarize(runs: list[RunMetrics]) -> dict:
    """The figures of a Monte Carlo (see the module doc)."""
    ev = [e for r in runs for e in r.events]
    fast = [e for e in ev if e.t_fast is not None]
    delays_fast_onset = [e.delay for e in fast if e.detected]
    delays_fast = [e.delay_fast for e in fast if e.detected]
    delays_all = [e.delay for e in ev if e.detected]
    roll_h = sum(r.rolling_time for r in runs) / 3600
    n_false = sum(r.false_alarms for r in runs)
    mu05 = [e.mu_error_05 for e in ev if e.mu_error_05 is not None]
    cov = lambda key: (sum(getattr(r, key)[0] for r in runs), sum(getattr(r, key)[1] for r in runs))  # noqa: E731
    c_all, c_sl, c_ro = cov("cover_mu"), cov("cover_mu_slide"), cov("cover_mu_roll")
    labels = sorted({k for r in runs for k in r.cover_state})
    states = {k: sum(r.cover_state[k][0] for r in runs if k in r.cover_state)
              / max(1, sum(r.cover_state[k][1] for r in runs if k in r.cover_state)) for k in labels}
    nees_n = sum(r.nees_n for r in runs)
    nis_n = sum(r.nis_n for r in runs)
    mu_n = sum(r.mu_n for r in runs)
    out = {
        "runs": len(runs),
        "events": len(ev),
        "fast_events": len(fast),
        "missed_fast": sum(1 for e in fast if not e.detected),
        "missed_all": sum(1 for e in ev if not e.detected),
        "missed_slow_peak_mm_s": [round(1e3 * e.peak, 2) for e in ev if not e.detected and e.t_fast is None],
        "delay_median_fast": _pct(delays_fast_onset, 50),
        "delay_p90_fast": _pct(delays_fast_onset, 90),
        "delay5_median": _pct(delays_fast, 50),
        "delay5_p90": _pct(delays_fast, 90),
        "delay_median_all": _pct(delays_all, 50),
        "delays_fast": delays_fast_onset,
        "delays5": delays_fast,
        "false_alarms": n_false,
        "rolling_hours": roll_h,
        "false_per_hour": n_false / roll_h if roll_h else float("nan"),
        "false_per_hour_upper95": poisson_upper(n_false) / roll_h if roll_h else float("nan"),
        "alarm_fraction_rolling": sum(r.alarm_rolling_samples for r in runs) / max(1, sum(r.rolling_samples
                                                                                         for r in runs)),
        "mu_events_05": len(mu05),
        "mu_err05_median": _pct(mu05, 50),
        "mu_err05_p90": _pct(mu05, 90),
        "mu_within_002": (sum(1 for v in mu05 if v <= 0.02) / len(mu05)) if mu05 else float("nan"),
        "mu_rms_after": math.sqrt(sum(r.mu_sq for r in runs) / mu_n) if mu_n else float("nan"),
        "cover_mu": c_all[0] / max(1, c_all[1]),
        "cover_mu_slide": c_sl[0] / max(1, c_sl[1]),
        "cover_mu_roll": c_ro[0] / max(1, c_ro[1]),
        "cover_states": states,
        "nees_per_dim": (sum(r.nees for r in runs) / nees_n / runs[0].nees_dim) if nees_n and runs[0].nees_dim
        else float("nan"),
        "nees_per_dim_median_run": float(np.median([r.nees / r.nees_n / r.nees_dim for r in runs if r.nees_n]))
        if nees_n else float("nan"),
        "nis_per_dim": (sum(r.nis for r in runs) / nis_n / runs[0].ny) if nis_n else float("nan"),
    }
    return out


def roc(truths, t_list, p_list, thresholds) -> list[dict]:
    """False alarms per hour of rolling and the median delay of the fast events (and
    missed fraction) as the alarm threshold varies."""
    rows = []
    for th in thresholds:
        runs = [evaluate_run(tr, t, p, th) for tr, t, p in zip(truths, t_list, p_list)]
        s = summarize(runs)
        rows.append({"threshold": float(th), "false_per_hour": s["false_per_hour"],
                     "delay_median_fast": s["delay_median_fast"], "delay5_median": s["delay5_median"],
                     "missed_fast": s["missed_fast"], "fast_events": s["fast_events"]})
    return rows
