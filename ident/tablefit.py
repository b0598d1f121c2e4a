"""Tables: first order plus dead time from a table's input and output columns.

The table experiment beside the ship one (:mod:`ident.pipeline`): read the table
(:func:`ident.tables.read_table`), clean it, build the FOPDT experiment
(:func:`ident.segment.fopdt_experiment`), fit it, and assemble the result; and predict
another table with the fitted model (MATLAB's ``compare``). The model is
``dy/dt = (K (u(t - theta) - u0) + y0 - y) / tau`` (docs/tables.md).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pandas as pd

from ident import assemble as asm
from ident import segment as seg
from ident.errors import InsufficientDataError, UsageError
from ident.fit import fit_experiment
from ident.results import EntityResult, FileResult
from ident.segment import fopdt_experiment

__all__ = ["identify_table", "predict_table"]


def identify_table(
    path: str | os.PathLike,
    *,
    time: str | None,
    input: str | None,  # noqa: A002
    output: str | None,
    robust: bool = False,
    max_dead_time_s: float | None = None,
    sep: str | None = None,
    decimal: str | None = None,
) -> FileResult:
    """Fit gain K, tau, dead time theta and the initial offset to a table's columns.

    Parameters
    ----------
    path : str or PathLike
        A table pandas reads (CSV, ...).
    time, input, output : str
        Column names: time (s), input u (optional), output y.
    robust : bool
        Soft-L1 loss, for outliers.
    max_dead_time_s : float, optional
        Upper bound of the dead time, s (default a quarter of the record).
    sep, decimal : str, optional
        Column separator and decimal mark (default: detected).

    Returns
    -------
    FileResult
        One entity, named after the output column.

    Raises
    ------
    ConfigError
        A column name is missing.
    InsufficientDataError
        Fewer than 5 usable rows, or an input that never changes.

    Notes
    -----
    The model is ``dy/dt = (K (u(t - theta) - u0) + y0 - y) / tau``
    (:func:`ident.segment.fopdt_experiment`). Without ``input`` (an output-only
    table, e.g. a speed trace) the output is segmented blindly, as a log without
    commands is (:func:`ident.pipeline.identify_entity`). ``sep``/``decimal`` are passed to
    :func:`ident.read.read_table`.
    """
    from ident.read import read_table
    from ident.tables import output_only_tables, require_columns

    require_columns(path, time=time, output=output, sep=sep, decimal=decimal)
    df = read_table(path, time=time, input=input, output=output, sep=sep, decimal=decimal)
    if input is None:
        from ident.pipeline import identify_entity  # the ship path, for a speed trace

        e = identify_entity(str(output), *output_only_tables(df))
        e = dataclasses.replace(
            e,
            notes=tuple(df.attrs["notes"]) + e.notes,
            units=df.attrs["units"]["y"] or e.units,
        )
        return FileResult(path=str(path), entities=(e,))
    t_all = df["t_s"].to_numpy(dtype=float)
    uy = df[["u", "y"]].to_numpy(dtype=float)
    keep, notes = seg.clean_samples(t_all, uy)
    notes = list(df.attrs["notes"]) + list(notes)
    t, u, y = t_all[keep], uy[keep, 0], uy[keep, 1]
    if t.size < 5:
        raise InsufficientDataError(f"{path}: {t.size} usable row(s); at least 5 are needed")
    if np.all(u == u[0]):
        raise InsufficientDataError(
            f"{path}: input column {input!r} never changes: no excitation to fit a model to"
        )
    if max_dead_time_s is None:
        max_dead_time_s = 0.25 * float(np.ptp(t))
    at_rest, drift = seg.starts_at_rest(t, u, y)
    ex = fopdt_experiment(t, u, y, max_dead_time_s, at_rest=at_rest, name=str(output))
    res = fit_experiment(ex, robust=robust)
    if not at_rest:
        notes.append(
            f"the output drifts by {drift:.4g} before the input first changes: it is not at "
            "rest when the log starts, so its initial value is fitted too"
        )
    cfg = asm.configuration_result(
        ex,
        res,
        asm.noise_floor(y),
        notes,
        n_segments=int(ex.change_times.size),
        n_samples=int(t.size),
        kind="table",
        label=str(output),
    )
    if not res.success:
        notes.append(f"fit did not converge: {res.message}")
    dead = cfg.dead_time_s
    if dead is not None and dead.value >= 0.999 * max_dead_time_s:
        notes.append(f"dead time at its bound {max_dead_time_s:.4g} s")
    notes.append(
        f"first order plus dead time: y0 = {res.initial[0]:.6g}, u0 = {u[0]:.6g} "
        f"({input} -> {output})"
    )
    shift = float(res.shift_s[0])
    T_eff = ex.change_times + np.r_[0.0, np.full(ex.change_times.size - 1, shift)]
    seg_results, sample_seg = asm.simple_segments(
        ex, res, T_eff, ex.change_times, [f"input {w + u[0]:.6g}" for w in ex.w[:, 0]]
    )
    entity = asm.entity_result(
        str(output),
        [cfg],
        notes,
        seg_results,
        res,
        sample_seg,
        kind="table",
        measured="output",
        units=df.attrs["units"]["y"],
        timing="dead_time",
        dead_time_index=res.shift_index[0],
    )
    return FileResult(path=str(path), entities=(entity,))


def predict_table(
    entity: EntityResult,
    path: str | os.PathLike,
    *,
    time: str,
    input: str,  # noqa: A002
    output: str,
) -> pd.DataFrame:
    """Predict another table's output with a fitted first-order-plus-dead-time model.

    The model keeps its gain, time constant and dead time; the new data's first output
    sample is its rest level and its first input its operating point (the process is
    assumed at rest when that log starts).

    Parameters
    ----------
    entity : EntityResult
        A result of :func:`identify_table`.
    path : str or PathLike
        The table to predict.
    time, input, output : str
        Its column names.

    Returns
    -------
    DataFrame
        Columns ``t_s, u, y, yhat`` for the usable rows.

    Raises
    ------
    TypeError
        ``entity`` is not an EntityResult.
    UsageError
        ``entity`` is not a fitted table result.
    """
    from ident.read import read_table

    if not isinstance(entity, EntityResult):
        raise TypeError(f"predict_table needs an EntityResult, got {type(entity).__name__}")
    if entity.kind != "table" or entity.fit is None:
        raise UsageError(
            f"predict_table needs the result of identify_table (entity {entity.entity!r} "
            f"is a {entity.kind}{'' if entity.fit is not None else ', not fitted'})"
        )
    df = read_table(path, time=time, input=input, output=output)
    t_all = df["t_s"].to_numpy(dtype=float)
    uy = df[["u", "y"]].to_numpy(dtype=float)
    keep, _ = seg.clean_samples(t_all, uy)
    t, u, y = t_all[keep], uy[keep, 0], uy[keep, 1]
    if t.size == 0:
        raise InsufficientDataError(f"{path}: no usable row to predict")
    commands = pd.DataFrame({"t_s": t, "u": u})
    yhat = entity.fit.predict(t, commands, initial=[y[0]], input_offset=float(u[0]))
    return pd.DataFrame({"t_s": t, "u": u, "y": y, "yhat": yhat[:, 0]})
