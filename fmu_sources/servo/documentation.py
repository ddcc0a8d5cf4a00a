"""Render an FMU's ``documentation/index.html`` from its metadata tables.

The page is generated from the same :class:`~.parameters.Parameter` and
:class:`~.fmi_slave.Port` tables that register the FMI variables, so it cannot drift
from the modelDescription.
"""
from __future__ import annotations

from html import escape


def _table(headers, rows) -> str:
    head = "".join(f"<th>{escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _initial_dependencies(port) -> str:
    """What the value of ``port`` read in Initialization Mode depends on, in words."""
    if port.initial_depends_on is not None:
        return ", ".join(port.initial_depends_on) or "none"
    if port.depends_on is None:
        return "all inputs and every parameter"
    return ", ".join((*port.depends_on, "every parameter"))


def render(slave_class) -> str:
    """HTML page describing ``slave_class`` (a :class:`~.fmi_slave.ServoSlave` subclass)."""
    name = slave_class.__name__
    params = [(p.name, p.unit, f"{p.default:g}", p.range_text(), p.description, p.source)
              for p in slave_class.PARAMETERS]
    inputs = [(p.name, p.unit, p.description) for p in slave_class.INPUTS]
    outputs = [(p.name, p.unit, p.description,
                "all inputs" if p.depends_on is None else (", ".join(p.depends_on) or "none (state only)"),
                _initial_dependencies(p))
               for p in slave_class.OUTPUTS]
    equations = "".join(f"<li><code>{escape(line)}</code></li>" for line in getattr(slave_class, "EQUATIONS", ()))
    de = slave_class.DEFAULT_EXPERIMENT
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{escape(name)}</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #999;padding:2px 6px;text-align:left}}</style></head>
<body>
<h1>{escape(name)}</h1>
<p>{escape(slave_class.DESCRIPTION)}</p>
<h2>Equations</h2><ul>{equations}</ul>
<h2>Inputs</h2>{_table(("name", "unit", "description"), inputs)}
<h2>Outputs</h2>{_table(("name", "unit", "description", "direct dependency on",
                          "in Initialization Mode depends on"), outputs)}
<h2>Parameters</h2>{_table(("name", "unit", "default", "allowed range", "description", "source"), params)}
<h2>Default experiment</h2>
<p>start {de.start_time} s, stop {de.stop_time} s, communication step {de.step_size} s.</p>
<h2>Run-time requirements</h2>
<p>The model is Python code (pythonfmu). The FMU needs no external tool: its Linux
binary loads a CPython runtime as a shared library into the importing process, of the
version the FMU was built with, with <code>numpy</code> importable. Inside a Python
process (fmpy, libcosimpy, PyFMI) that process's interpreter is used. In any other host
the binary loads <code>$SERVO_FMU_LIBPYTHON</code>, else the build machine's libpython
where it exists, else the system's; the interpreter's home is <code>$PYTHONHOME</code>,
else the build's where it exists, else the prefix of the loaded libpython; its module
path is <code>$PYTHONPATH</code>, else the build's site-packages where they exist. If
none is usable, <code>fmi2Instantiate</code> returns NULL and logs what is missing and
which of these variables to set. The win64 binary is pythonfmu's own, without these
rules. See the project's README, section "Using the FMUs in other tools".</p>
<h2>Errors</h2>
<p>A parameter outside its allowed range makes <code>fmi2ExitInitializationMode</code>
return fmi2Error; a NaN or infinite input makes <code>fmi2DoStep</code> return fmi2Error.
Both log a message naming the variable, its value, the allowed range or the time.</p>
</body></html>
"""


def markdown_parameter_table(parameters) -> str:
    """Markdown table of a parameter table (name, unit, default, range, description, source)."""
    lines = ["| name | unit | default | allowed range | description | source |",
             "| --- | --- | --- | --- | --- | --- |"]
    for p in parameters:
        lines.append(f"| `{p.name}` | {p.unit or '-'} | {p.default:g} | {p.range_text()} | "
                     f"{p.description} | {p.source} |")
    return "\n".join(lines) + "\n"


def markdown_ports_table(inputs, outputs) -> str:
    """Markdown table of the inputs and outputs of an FMU."""
    lines = ["| variable | causality | unit | description |", "| --- | --- | --- | --- |"]
    for kind, ports in (("input", inputs), ("output", outputs)):
        for port in ports:
            lines.append(f"| `{port.name}` | {kind} | {port.unit or '-'} | {port.description} |")
    return "\n".join(lines) + "\n"
