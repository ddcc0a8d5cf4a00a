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
* a figure series needing a missing column; a figure with no series left. A figure that
  keeps some of its series is titled by what it still draws (``FigureSpec.title_of``: the
  series' own ``title``, e.g. "Friction torque" without "and its estimate").

The record of what went (``skipped``: missing columns, measures, figures and series)
goes into metrics.json and one warning line (:func:`warning`). A column missing from an
instance whose FMU is the one the system file names is not dropped: that is a wrong
name, and ``check_system`` reports it as an error.

The same holds for the system's links: a connection or a source target that names an input or
output a swapped-in FMU does not have is skipped (``skipped.links``, in the same warning line;
an input it leaves unfed is then warned about as any input that nothing feeds). What the
instance must keep is what makes it part of the loop: at least one of the inputs the system
feeds from another instance and at least one of the outputs the system takes from it (a
controller needs ``u`` and one measured input, ``theta`` or ``omega``; a plant ``u`` and one of
``theta``, ``omega``); an FMU with none left is refused (:func:`missing_links` says which).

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


def _has(models: Mapping[str, Any], system: System, ref: str, causality: str) -> bool:
    inst, name = split_ref(ref)
    if inst not in system.swapped or inst not in models:
        return True
    v = models[inst].variables.get(name)
    return v is not None and v.causality == causality


def missing_links(system: System, models: Mapping[str, Any]) -> list[str]:
    """``"a.y -> b.u"`` of every connection and ``"source #i -> b.u"`` of every source target
    that names a variable a swapped instance's FMU lacks; ConfigError when a swapped instance
    keeps none of the connected inputs or none of the connected outputs the system gives it."""
    from .errors import ConfigError
    gone = []
    for c in system.connections:
        if not (_has(models, system, c.source, "output") and _has(models, system, c.target, "input")):
            gone.append(f"{c.source} -> {c.target}")
    for i, s in enumerate(system.sources, start=1):
        gone += [f"source #{i} -> {t}" for t in s.targets if not _has(models, system, t, "input")]
    for inst in sorted(system.swapped & set(models)):
        for end, causality, side in (("target", "input", "inputs"), ("source", "output", "outputs")):
            refs = [getattr(c, end) for c in system.connections if split_ref(getattr(c, end))[0] == inst]
            if refs and not any(_has(models, system, r, causality) for r in refs):
                names = ", ".join(dict.fromkeys(split_ref(r)[1] for r in refs))
                have = getattr(models[inst], side)
                raise ConfigError(f"instance '{inst}' ({models[inst].path.name}) has none of the {side} the system "
                                  f"connects ({names}): it would not be part of the loop (its {side}: "
                                  f"{', '.join(have) or 'none'})")
    return gone


def _without_links(system: System, gone: list[str]) -> System:
    new = copy.copy(system)
    new.connections = [c for c in system.connections if f"{c.source} -> {c.target}" not in gone]
    new.sources = []
    for i, s in enumerate(system.sources, start=1):
        targets = {t: o for t, o in s.targets.items() if f"source #{i} -> {t}" not in gone}
        if targets:
            new.sources.append(type(s)(s.spec, targets))
    return new


def usable(system: System, models: Mapping[str, Any]) -> tuple[System, dict]:
    """(the system without the measures and figures that need a missing column and without
    the optional parameters its FMUs lack, skipped); the system itself and ``{}`` when
    nothing is missing."""
    missing = set(missing_columns(system, models))
    params = missing_parameters(system, models)
    links = missing_links(system, models)
    if links:
        system = _without_links(system, links)
        links = link_notes(links, models, system)
    if params:
        system = copy.copy(system)
        system.instances = {n: copy.deepcopy(s) for n, s in system.instances.items()}
        for ref in params:
            inst, name = split_ref(ref)
            del system.instances[inst].parameters[name]
    if not missing:
        early = {"parameters": params} if params else {}
        if links:
            early["links"] = links
        return system, early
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
            g.title = f.title_of(keep)          # says only what is drawn
            figures.append(g)
        else:
            dropped.append(f.file)
    new.figures = figures
    skipped = {"columns": sorted(missing, key=list(dict.fromkeys(system.referenced_columns())).index),
               "measures": measures, "figures": dropped,
               "series": [s for s in series if s.split(":")[0] not in dropped]}
    if params:
        skipped["parameters"] = params
    if links:
        skipped["links"] = links
    return new, skipped


def _hint(link: str, models: Mapping[str, Any], fed: set) -> str:
    """`` (did you mean 'x'?)`` for the variable of ``link`` that its instance's FMU lacks: the
    nearest one of the right causality that no kept link uses yet (a hint at an input that is
    fed already would be wrong)."""
    import difflib
    for end, ref in zip(("output", "input"), link.split(" -> ")):
        inst, name = split_ref(ref) if "." in ref and not ref.startswith("source #") else (None, None)
        if inst in models and name not in models[inst].variables:
            pool = [n for n, v in models[inst].variables.items()
                    if v.causality == end and not (end == "input" and f"{inst}.{n}" in fed)]
            close = difflib.get_close_matches(name, pool, n=1, cutoff=0.6)
            return f" (did you mean '{close[0]}'?)" if close else ""
    return ""


def link_notes(links: list[str], models: Mapping[str, Any], system: System) -> list[str]:
    """The skipped links with a hint at the nearest variable the FMU has (``system``: the
    system without them, whose fed inputs are no hint)."""
    fed = system.fed_inputs()
    return [link + _hint(link, models, fed) for link in links]


def warning(skipped: dict, where: str = "metrics.json") -> str:
    """One line naming the missing columns and everything dropped because of them, and the
    scenario parameters not applied."""
    lines = []
    if skipped.get("parameters"):
        lines.append("scenario parameters not applied, the FMU has no such parameter: "
                     + ", ".join(skipped["parameters"]))
    if skipped.get("links"):
        lines.append("links skipped, the chosen FMU has no such variable: " + ", ".join(skipped["links"]))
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
