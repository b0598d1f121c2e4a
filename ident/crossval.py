"""crossval: how well a trained model predicts other data (MATLAB's ``compare``).

``ident fit train.csv --validate test.csv`` (and for MCAP logs) fits on the training
files, then predicts every validation file with the trained parameters and reports
MATLAB's fit, ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``, per entity:

- a table (first order plus dead time): :func:`ident.pipeline.predict_table` with the
  trained gain, time constant and dead time, the validation log's first output sample
  as its rest level;
- a log: each entity of the validation log that the training result holds is
  identified on its own (for its segments, command timing and initial states), then
  its output is recomputed with the *trained* tau and VMAX of each configuration (and
  the trained dead time, where both use one) by :func:`ident.fit.model_output`. Only
  the initial state of each continuous stretch comes from the validation data, as
  ``compare`` estimates initial conditions by default. An entity or a configuration
  the training data do not have is reported, with why, instead of a number.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["CrossValidation", "Prediction", "cross_validate"]


@dataclass(frozen=True, slots=True)
class Prediction:
    """The trained model of one entity on one validation file.

    Attributes
    ----------
    path : str
        The validation file.
    entity : str
        The entity (a table's output column).
    trained_on : str
        The training file whose model was used ("" when none).
    fit_percent : float or None
        MATLAB's fit on the validation data, % (None when it cannot be predicted).
    n_samples : int
        Samples compared.
    note : str
        Why there is no number, or how the prediction was made.
    """

    path: str
    entity: str
    trained_on: str
    fit_percent: float | None
    n_samples: int
    note: str = ""

    def to_dict(self) -> dict:
        fp = self.fit_percent
        return {
            "path": self.path,
            "entity": self.entity,
            "trained_on": self.trained_on,
            "fit_percent": fp if fp is not None and math.isfinite(fp) else None,
            "n_samples": self.n_samples,
            "note": self.note,
        }


@dataclass(frozen=True, slots=True)
class CrossValidation:
    """Every :class:`Prediction` of a ``--validate`` run."""

    predictions: tuple[Prediction, ...]

    def __repr__(self) -> str:
        return f"<CrossValidation {len(self.predictions)} prediction(s)>"

    def to_list(self) -> list[dict]:
        return [p.to_dict() for p in self.predictions]

    def summary(self) -> str:
        lines = ["validation (the trained model on other data, MATLAB's compare):"]
        for p in self.predictions:
            head = f"  {p.path}  entity {p.entity}: "
            if p.fit_percent is None or not math.isfinite(p.fit_percent):
                lines.append(head + f"not predicted ({p.note})")
            else:
                more = f"; {p.note}" if p.note else ""
                lines.append(
                    head + f"fit {p.fit_percent:.2f} % over {p.n_samples} samples "
                    f"(model from {p.trained_on}{more})"
                )
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()


def cross_validate(
    trained,
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    time: str | None = None,
    input: str | None = None,  # noqa: A002 - the column's role
    output: str | None = None,
    **identify_kwargs,
) -> CrossValidation:
    """Predict validation files with a trained identification.

    Parameters
    ----------
    trained : ident.results.Identification
        What :func:`ident.identify` returned for the training files.
    paths : path or sequence of paths
        Validation files of the same kind (tables with the same columns, or logs).
    time, input, output : str, optional
        Table columns, as for training.
    **identify_kwargs
        For logs: passed to :func:`ident.pipeline.identify` (``entity``, ``timing``,
        ``tick_s``, ...), as for training.

    Returns
    -------
    CrossValidation
    """
    from ident.pipeline import identify, predict_table
    from ident.validate import fit_percent

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    trained_entities = [(f.path, e) for f in trained.files for e in f.entities]
    out: list[Prediction] = []
    table = time is not None or input is not None or output is not None
    for path in paths:
        vpath = os.fspath(path)
        if table:
            for tpath, er in trained_entities:
                pred = predict_table(er, path, time=time, input=input, output=output)
                y, yhat = pred["y"].to_numpy(), pred["yhat"].to_numpy()
                out.append(Prediction(vpath, er.entity, tpath, fit_percent(y, yhat), len(pred)))
            continue
        known = {}
        for tpath, er in trained_entities:
            known.setdefault(er.entity, (tpath, er))
        for ver in identify(path, **identify_kwargs).files[0].entities:
            if ver.entity not in known:
                out.append(Prediction(vpath, ver.entity, "", None, 0, "not in the training data"))
                continue
            tpath, ter = known[ver.entity]
            fp, n, note = _predict_entity(ter, ver)
            out.append(Prediction(vpath, ver.entity, tpath, fp, n, note))
    return CrossValidation(tuple(out))


def _predict_entity(trained, valid) -> tuple[float | None, int, str]:
    """Fit % of ``trained``'s parameters on ``valid``'s experiment, samples, note."""
    from ident.fit import model_output
    from ident.validate import fit_percent

    ex, vfit = valid.experiment, valid.fit
    if ex is None or vfit is None:
        return None, 0, "not fitted on the validation data: " + "; ".join(valid.notes)
    if trained.fit is None:
        return None, 0, "no fitted model in the training data"
    by_modules = {tuple(c.modules): c for c in trained.configurations}
    tau = np.array(vfit.tau_s, dtype=float)
    gain = np.array(vfit.gain, dtype=float)
    groups = _group_configurations(valid)
    if groups is None:
        return None, 0, "cannot match the validation fit's configurations"
    for g, cfg in groups.items():
        name = ", ".join(cfg.modules) or "hull"
        t_cfg = by_modules.get(tuple(cfg.modules))
        if t_cfg is None:
            return None, 0, f"configuration {name} is not in the training data"
        t_tau = t_cfg.tau_s.value if t_cfg.tau_s is not None else None
        t_gain = t_cfg.vmax_mps.value if t_cfg.vmax_mps is not None else None
        if t_tau is None or t_gain is None:
            return None, 0, f"tau or VMAX of configuration {name} not identified in training"
        gain[g] = t_gain
        if cfg.group is not None:
            tau[cfg.group] = t_tau
    shift = np.array(vfit.shift_s, dtype=float)
    note = "initial states from the validation data"
    tshift = np.asarray(trained.fit.shift_s, dtype=float)
    if shift.size and trained.timing == valid.timing and tshift.shape == shift.shape:
        shift = tshift
        note += ", trained dead time"
    yhat = model_output(ex, tau, gain, shift, np.asarray(vfit.initial, dtype=float))
    ok = np.all(np.isfinite(ex.y), axis=1)
    return fit_percent(ex.y, yhat), int(ok.sum()), note


def _group_configurations(valid) -> dict | None:
    """Gain group of the validation fit -> its ConfigurationResult.

    Each configuration names its terminal-speed parameter (``gain_index``, an index
    into the fit's parameters); the fit's ``gain_index`` maps gain groups to those
    parameters, so the match is exact. None when a group used by the experiment has
    no configuration.
    """
    ex, fit = valid.experiment, valid.fit
    group_of = {int(p): g for g, p in enumerate(fit.gain_index)}
    out = {
        group_of[c.gain_index]: c
        for c in valid.configurations
        if c.gain_index is not None and c.gain_index in group_of
    }
    used = {int(g) for g in np.unique(ex.gain_group)}
    return out if used <= set(out) else None
