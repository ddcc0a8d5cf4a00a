"""Measures and figures that the chosen FMUs cannot feed are dropped, not the run.

A system names columns (``<instance>.<variable>``) in its metrics and figures. When an
instance's FMU was swapped in after the system was written (``cosim run --plant F.fmu``,
``--controller F.fmu``: ``System.swapped``), the new FMU may lack some of them, a foreign
plant with the bare interface ``u, T_load -> theta, omega`` has no ``T_friction``. Then
:func:`usable` returns a copy of the system without what needs a missing column:

* tracking needs both columns -> ``rms_tracking_error``, ``max_tracking_error``;
* control -> ``control_tv_per_s``;
* estimate ``k`` needs its estimate and truth -> ``k_nrmse``; ``lumped_nrmse`` sums all
  estimates, so it goes when any estimate goes;
* a figure series needing a missing column; a figure with no series left.

The record of what went (``skipped``: missing columns, measures, figures and series)
goes into metrics.json and one warning line (:func:`warning`). A column missing from an
instance whose FMU is the one the system file names is not dropped: that is a wrong
name, and ``check_system`` reports it as an error.

Parameters a named scenario sets on the controller (``controller_parameters``, e.g.
``u_max``) are marked optional (``System.optional_parameters``): an FMU without one runs
without it, listed under ``skipped.parameters`` and in the same warning line. A ``--set``
of a name the FMU lacks stays an error.
"""
from __future__ import annotations

import copy
from typing import Any, Mapping

from .system import System, split_ref


def missing_columns(system: System, models: Mapping[str, Any]) -> list[str]:
    """Referenced columns of swapped instances that their FMU does not have, in order."""
    out = []
    for col in dict.fromkeys(system.referenced_columns()):
        inst, name = split_ref(col, "column")
        if inst in system.swapped and inst in models and name not in models[inst].variables:
            out.append(col)
    return out


def missing_parameters(system: System, models: Mapping[str, Any]) -> list[str]:
    """``inst.name`` of the optional (scenario-set) parameters the instance's FMU lacks."""
    out = []
    for inst, names in system.optional_parameters.items():
        if inst in models and inst in system.instances:
            have = models[inst].parameter_names
            out += [f"{inst}.{n}" for n in system.instances[inst].parameters if n in names and n not in have]
    return out


def usable(system: System, models: Mapping[str, Any]) -> tuple[System, dict]:
    """(the system without the measures and figures that need a missing column and without
    the optional parameters its FMUs lack, skipped); the system itself and ``{}`` when
    nothing is missing."""
    missing = set(missing_columns(system, models))
    params = missing_parameters(system, models)
    if params:
        system = copy.copy(system)
        system.instances = {n: copy.deepcopy(s) for n, s in system.instances.items()}
        for ref in params:
            inst, name = split_ref(ref)
            del system.instances[inst].parameters[name]
    if not missing:
        return system, ({"parameters": params} if params else {})
    new = copy.copy(system)
    measures: list[str] = []
    m = system.metrics
    if m is not None:
        m = copy.deepcopy(m)
        if m.tracking and missing & set(m.tracking):
            m.tracking = None
            measures += ["rms_tracking_error", "max_tracking_error"]
        if m.control and m.control in missing:
            m.control = None
            measures.append("control_tv_per_s")
        gone = [k for k, e in m.estimates.items() if missing & {e.estimate, e.truth}]
        if gone:
            measures += [f"{k}_nrmse" for k in gone] + ["lumped_nrmse"]
            m.estimates = {k: e for k, e in m.estimates.items() if k not in gone}
        new.metrics = m
    figures, dropped, series = [], [], []
    for f in system.figures:
        keep = [s for s in f.series if not missing & {c for c in s.operands() if c}]
        series += [f"{f.file}: {s.label or (s.column or s.expr)}" for s in f.series if s not in keep]
        if keep:
            g = copy.copy(f)
            g.series = keep
            figures.append(g)
        else:
            dropped.append(f.file)
    new.figures = figures
    skipped = {"columns": sorted(missing, key=list(dict.fromkeys(system.referenced_columns())).index),
               "measures": measures, "figures": dropped,
               "series": [s for s in series if s.split(":")[0] not in dropped]}
    if params:
        skipped["parameters"] = params
    return new, skipped


def warning(skipped: dict, where: str = "metrics.json") -> str:
    """One line naming the missing columns and everything dropped because of them, and the
    scenario parameters not applied."""
    lines = []
    if skipped.get("parameters"):
        lines.append("scenario parameters not applied, the FMU has no such parameter: "
                     + ", ".join(skipped["parameters"]))
    if not skipped.get("columns"):
        return "; ".join(lines) + f" (listed under 'skipped' in {where})"
    parts = []
    if skipped.get("measures"):
        parts.append("measures " + ", ".join(skipped["measures"]))
    if skipped.get("figures"):
        parts.append("figures " + ", ".join(skipped["figures"]))
    if skipped.get("series"):
        parts.append("series " + "; ".join(skipped["series"]))
    lines.append(f"the chosen FMUs have no {', '.join(skipped['columns'])}: skipped "
                 + ("; ".join(parts) or "nothing"))
    return "; ".join(lines) + f" (listed under 'skipped' in {where})"
