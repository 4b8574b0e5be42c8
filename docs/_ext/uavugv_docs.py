"""Sphinx extension of the uavugv_env documentation.

- The ``uavugv-docstring`` directive renders an object's docstring written in Markdown (the
  environments' specifications, in the Farama manner: ``## Action Space`` sections, tables,
  ``>>>`` examples) as MyST Markdown in the page::

      ```{uavugv-docstring} uavugv_env.envs.parallel.UavUgvParallelEnv
      :heading-offset: 0
      ```

  reST roles in it (``:class:`X```) become MyST roles, ``>>>`` examples become ``pycon``
  code blocks, and ``:heading-offset: k`` adds k levels to every heading.
- autodoc shows a pointer to the environment page instead of those Markdown docstrings
  (they are not reST).
- At ``builder-inited`` the figures and tables of the site are made from the package
  (:mod:`figures`): the env's rendered frame and GIF, and the paper reproduction.

Environment variables: ``UAVUGV_DOCS_QUICK=1`` (small budgets everywhere: a short GIF, a
shortened paper run when none is given, the notebooks' quick mode), ``UAVUGV_DOCS_PAPER_DIR``
(a finished ``uavugv paper`` run; default ``runs/demo`` when it holds ``summary.json``).
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
from pathlib import Path

import figures
from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective

ROLE = re.compile(r"(?<![\w`{]):([a-z]+(?::[a-z]+)?):`")
HEADING = re.compile(r"^(#{1,6}) ")
# Docstrings written in Markdown (the env specifications) start their sections like this.
MARKDOWN_SECTION = re.compile(r"^## \w", re.M)
ENV_PAGE = "envs/uavugv"


def quick() -> bool:
    return os.environ.get("UAVUGV_DOCS_QUICK", "") not in ("", "0")


def import_object(path: str):
    """The object at a dotted ``path`` (module, then attributes)."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(f"cannot import {path!r}")


def markdown_docstring(doc: str, heading_offset: int = 0) -> list[str]:
    """The lines of a Markdown docstring, ready for MyST (roles, examples, headings)."""
    out: list[str] = []
    lines = doc.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith(">>> "):
            block = []
            while i < len(lines) and lines[i].strip():
                block.append(lines[i])
                i += 1
            out += ["```pycon", *block, "```"]
            continue
        if heading_offset and HEADING.match(line):
            line = "#" * heading_offset + line
        out.append(ROLE.sub(r"{\1}`", line))
        i += 1
    return out


class DocstringDirective(SphinxDirective):
    """Render the Markdown docstring of the object named by the argument."""

    required_arguments = 1
    option_spec = {"heading-offset": directives.nonnegative_int}

    def run(self) -> list[nodes.Node]:
        obj = import_object(self.arguments[0])
        doc = inspect.getdoc(obj)
        if not doc:
            raise self.error(f"{self.arguments[0]} has no docstring")
        source = inspect.getsourcefile(obj)
        if source:
            self.env.note_dependency(source)
        lines = markdown_docstring(doc, self.options.get("heading-offset", 0))
        container = nodes.container(classes=["uavugv-docstring"])
        self.state.nested_parse(
            StringList(lines, source=self.arguments[0]),
            self.content_offset,
            container,
            match_titles=True,
        )
        return container.children


FIELD = re.compile(r"^([A-Za-z_]\w*): (.*)$")
# the Google-style sections napoleon renders itself
NAPOLEON_SECTIONS = {
    "args",
    "arguments",
    "attention",
    "attributes",
    "caution",
    "danger",
    "error",
    "example",
    "examples",
    "hint",
    "important",
    "keyword args",
    "keyword arguments",
    "methods",
    "note",
    "notes",
    "other parameters",
    "parameters",
    "receive",
    "receives",
    "return",
    "returns",
    "raise",
    "raises",
    "references",
    "see also",
    "tip",
    "todo",
    "warning",
    "warnings",
    "warn",
    "warns",
    "yield",
    "yields",
}


def titled_field_groups(app, what, name, obj, options, lines):
    """autodoc (before napoleon): ``Some heading:`` over indented ``name: text`` entries.

    Dataclass docstrings group their fields under free-form headings (``Measurement
    model:``, ``UAV state (the UAV's own estimator):``) that napoleon does not know; each
    group becomes a rubric and a field list.
    """
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        head = line.rstrip()
        indent = len(line) - len(line.lstrip())
        block: list[str] = []
        j = i + 1
        if head.endswith(":") and head.strip()[:-1].lower() not in NAPOLEON_SECTIONS:
            while j < len(lines) and (
                not lines[j].strip() or len(lines[j]) - len(lines[j].lstrip()) > indent
            ):
                block.append(lines[j])
                j += 1
        while block and not block[-1].strip():
            block.pop()
            j -= 1
        entry = min((len(b) - len(b.lstrip()) for b in block if b.strip()), default=0)
        firsts = [b[entry:] for b in block if b.strip() and len(b) - len(b.lstrip()) == entry]
        if not block or not all(FIELD.match(f) for f in firsts):
            out.append(line)
            i += 1
            continue
        pad = " " * indent
        out += [f"{pad}.. rubric:: {head.strip()[:-1]}", ""]
        for b in block:
            if b.strip() and len(b) - len(b.lstrip()) == entry:
                out.append(f"{pad}:{b[entry:]}")
            else:
                out.append(pad + "   " + b.strip() if b.strip() else "")
        out.append("")
        i = j
    lines[:] = out


def point_to_env_page(app, what, name, obj, options, lines):
    """autodoc: a Markdown docstring is replaced by a link to the page that renders it."""
    if what == "class" and MARKDOWN_SECTION.search("\n".join(lines)):
        first = lines[0] if lines else ""
        lines[:] = [first, "", f"The full specification is on the :doc:`/{ENV_PAGE}` page.", ""]


def make_figures(app) -> None:
    src = Path(app.srcdir)
    out = src / "_generated"
    figures.env_figures(out, frames=30 if quick() else 120)
    figures.paper_results(out / "paper", os.environ.get("UAVUGV_DOCS_PAPER_DIR") or None, quick())


def setup(app):
    app.add_directive("uavugv-docstring", DocstringDirective)
    app.connect("autodoc-process-docstring", titled_field_groups, priority=400)
    app.connect("autodoc-process-docstring", point_to_env_page)
    app.connect("builder-inited", make_figures)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
