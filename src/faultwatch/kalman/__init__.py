"""Identified low-order models and a Kalman filter: innovations as residuals.

:class:`KalmanMonitor` (``faultwatch fit --method kalman``) learns, from
fault-free runs, one output-error model per measured output, driven by the
commanded plant inputs, and runs a time-varying Kalman filter on it. Its whitened
innovations go into a MEWMA; the limit and the release level of the alarm come
from cross-validated training statistics.

1. **Identification (output-error, per output).** Each output is modelled as

   ``y(k) = c + d'φ(u(k-1)) + Σ_l f_l' z(u(k-l)) + Σ_i s_i(k)`` with
   ``s_i(k+1) = p_i s_i(k) + (1 - p_i) b_i'φ(u(k))``

   a Hammerstein model: ``φ`` holds each autoscaled plant input ``z`` and hinges
   ``max(z - κ, 0)`` (dead bands, saturations, a curved steady-state map), the
   linear part has ``n_f`` real poles ``p_i = exp(-1/τ_i)`` and an FIR part of up to
   32 lags (fast decaying dynamics such as a shaft mode, without filter states).
   For given poles the model is linear in ``(c, d, f, b)``, so the simulation
   (output-error) fit is a least-squares problem. The poles (greedily, one at a
   time, from a geometric grid of time constants), their number, the hinge set and
   the FIR length are chosen by cross-validation of the simulation error over
   contiguous blocks of the runs. Gram matrices of every candidate column are
   formed once, so each candidate costs a small solve per fold. Where it measures
   better, an output gets the physics-shaped model
   ``y(k+1) = y(k) + a ŷ_l(k) + b sqrt(y(k)) + c`` instead (a level fed by another
   output's prediction and drained through a valve), run as an extended Kalman
   filter; in closed loop, while its driver's channel is in doubt, two filters run
   (driver reading right: an actuator fault the controller compensates; driver
   reading wrong: a sensor fault) and the one the output agrees with is used. See
   docs/detector.md for these and the re-anchoring rules (``step_hold``: a
   constant offset of the locked-out innovation, a sensor step, is not re-anchored).
2. **Set-points are not plant inputs.** A command that an output tracks (a
   set-point given with ``--commands setpoint,u_cmd``) is recognised (the output
   stays within 2 % of its range of it on the median sample, and it is piecewise
   constant) and not used to predict the plant: in closed loop the output follows
   the set-point even when the sensor is faulty, so a model on the set-point would
   hide sensor faults. The controller output, computed from the faulty reading,
   carries the fault's effect; the plant model from it reveals it.
3. **Kalman filter.** Each output's model is a small state-space system (one state
   per pole). The filter starts from the steady state of the first command with a
   covariance as large as the output's range, so a record that starts mid-operation
   (a warm start, any level) or from rest is located from the data within a few of
   the model's time constants. Process noise is set per output by a rule: the
   steady-state filter keeps ``retention`` (80 %) of a persistent bias in the
   innovation, i.e. the measurements correct the model only as much as a fault can
   afford. The update is skipped for an innovation beyond ``protect`` standard
   deviations (its covariance then grows), so a fault does not pull the state, and
   for an identified output also while the EWMA of its whitened innovations is
   beyond ``smooth_protect`` times its white-noise spread (a moderate persistent
   fault, under ``protect`` per sample, is not absorbed either).
4. **Statistic.** The innovations divided by their predicted standard deviation
   and by the normal spread of their operating region (quantile bins of the plant
   input; the spread from the cross-validated training innovations, at least 1)
   go into a MEWMA (``lam`` = λ); ``T² = z' Σ_z⁻¹ z`` with ``Σ_z`` the covariance
   of ``z`` on the cross-validated training innovations.
5. **Limits and alarm.** Each training fold is filtered by the model fitted
   without it, started cold, as a new record. The limit is the ``quantile`` of
   these cross-validated T² values where the held-out model interpolates (every
   output inside the range of the other folds' data: a start-up held out is an
   extrapolation the full model does not make; so are the model's settling time
   and the MEWMA's memory after it), times a margin raised until the
   alarm logic alarms on at most ``target_alarm_rate`` of them; the release level
   is their ``release_quantile``. An alarm starts after ``on_delay + 1`` samples
   above the limit and ends after ``off_delay + 1`` samples below the release
   level (one fault, one alarm; normal operation ends it).

Why no identification package: ``nfoursid`` (N4SID) needed 20 s for a 24 000-sample
motor run, fits one linear model to one record (no offsets, dead bands or several
runs) and returned a spurious slow pole (0.986 against the physical 0.89);
python-control has Kalman gains but no identification; the equation-error (NARX)
fits of ``sysidentpy`` are biased on oversampled, noisy data (a tank level moves
1e-4 cm per sample under 0.03 cm of noise). The separable least squares here is
exact for output error, handles several runs and takes seconds for a million rows.

The package:

- :mod:`faultwatch.kalman.estimator`: :class:`KalmanMonitor`, parameters, fit,
  scoring and persistence;
- :mod:`faultwatch.kalman.identification`: the models from fault-free runs (1-2);
- :mod:`faultwatch.kalman.filtering`: the filters over a chunk (3);
- :mod:`faultwatch.kalman.calibration`: the statistic's scales and the limits by
  cross-validation over the runs' blocks, the margin, the CUSUM hold level (4-5);
- :mod:`faultwatch.kalman.kernels`: the per-sample recursions (the filters, the
  closed-loop test, the row sums that must not depend on the chunking), compiled
  kernels (:mod:`faultwatch._kernels`);
- :mod:`faultwatch.kalman.model`: :class:`KalmanState`, :class:`OutputModel` and
  the named results passed between the steps.

Every step of :meth:`KalmanMonitor.evaluate` is causal and carries its state
(:class:`KalmanState`, JSON-able), so chunked scoring equals batch scoring.

May import: :mod:`faultwatch.kalman.estimator`, :mod:`faultwatch.kalman.model`.
"""

from .estimator import KalmanMonitor
from .model import KalmanState, OutputModel

__all__ = ["KalmanMonitor", "KalmanState", "OutputModel"]
