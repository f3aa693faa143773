"""Sphinx extension of the trav-env docs: pages generated from the code and the results.

Directives (used in the MyST pages):

``env-doc``
    A section (``## Title``) of an environment class docstring, rendered; the
    docstrings are written for ``help()`` with Markdown-style headings and pipe tables,
    which :func:`docstring_to_rst` turns into reStructuredText.
``config-table``
    Every key of a :class:`~trav_env.envs.config.ConfigSchema` with its default and doc
    (the same data as ``schema.describe()``); ``:base:`` marks the keys a schema adds to
    or changes from another.
``results-table``
    A table of ``docs/results/*.json`` (see :mod:`results`), with the command that made
    its data.

Autodoc passes every docstring through :func:`docstring_to_rst` too.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import json
import re
from pathlib import Path
from typing import Any

import results
from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.util.docutils import SphinxDirective

DOCS = Path(__file__).resolve().parents[1]

_HEADING = re.compile(r"^(\s*)## (.+?)\s*$")
_TABLE_ROW = re.compile(r"^\s*\|.*\|\s*$")
_SEPARATOR = re.compile(r"^[\s|:\-]+$")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _table_to_rst(rows: list[str], indent: str) -> list[str]:
    """A pipe table (header, separator, rows; a row whose first cell is empty continues
    the row above) as a ``list-table``."""
    table: list[list[str]] = []
    for line in rows:
        if _SEPARATOR.match(line):
            continue
        cells = _cells(line)
        if table and not cells[0] and len(cells) == len(table[-1]):
            table[-1] = [f"{a} {b}".strip() for a, b in zip(table[-1], cells, strict=True)]
        else:
            table.append(cells)
    out = [f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
    for row in table:
        for j, cell in enumerate(row):
            out.append(f"{indent}   {'* -' if j == 0 else '  -'} {cell or ' '}")
    return [*out, ""]


def docstring_to_rst(lines: list[str]) -> list[str]:
    """Markdown-style headings (``## Title``) as rubrics and pipe tables as list-tables;
    every other line unchanged."""
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        heading = _HEADING.match(line)
        if heading:
            out += ["", f"{heading.group(1)}.. rubric:: {heading.group(2)}", ""]
            i += 1
            continue
        if _TABLE_ROW.match(line) and i + 1 < len(lines) and _SEPARATOR.match(lines[i + 1]):
            j = i
            while j < len(lines) and _TABLE_ROW.match(lines[j]):
                j += 1
            indent = line[: len(line) - len(line.lstrip())]
            if out and out[-1].strip():
                out.append("")
            out += _table_to_rst(lines[i:j], indent)
            i = j
            continue
        out.append(line)
        i += 1
    return out


def _process_docstring(app, what, name, obj, options, lines: list[str]) -> None:
    """Before napoleon: Markdown-style headings and tables as reStructuredText."""
    lines[:] = docstring_to_rst(lines)


def _annotated_attribute(path: str) -> str | None:
    """``module.Class.name`` of an attribute declared by annotation only (no class value),
    in the class of the MRO that declares it."""
    head, _, last = path.rpartition(".")
    try:
        parent = _import(head) if head else None
    except (ImportError, AttributeError, ValueError):
        return None
    if isinstance(parent, type):
        for base in parent.__mro__:
            if last in getattr(base, "__annotations__", {}):
                return f"{base.__module__}.{base.__qualname__}.{last}"
        for base in parent.__mro__:  # an instance attribute, set in a method
            try:
                source = inspect.getsource(base)
            except (OSError, TypeError):
                continue
            if re.search(rf"\bself\.{re.escape(last)}\s*[:=]", source):
                return f"{base.__module__}.{base.__qualname__}.{last}"
    return None


@functools.cache
def _canonical(target: str, module: str | None, cls: str | None) -> tuple[str, Any] | None:
    """The full name and object a short reference names in ``module`` (and ``cls``): a
    name imported into the module, a re-export, an attribute of a base class."""
    scopes = []
    if module and cls:
        scopes.append(f"{module}.{cls}")
    if module:
        scopes.append(module)
    scopes.append("")
    for scope in scopes:
        path = f"{scope}.{target}" if scope else target
        try:
            obj = _import(path)
        except (ImportError, AttributeError, ValueError):
            attribute = _annotated_attribute(path)
            if attribute:
                return attribute, None
            continue
        owner = getattr(obj, "__module__", None)
        qualname = getattr(obj, "__qualname__", None)
        routine = inspect.isfunction(obj) or inspect.isroutine(obj)
        if (isinstance(obj, type) or routine) and owner and qualname:
            return f"{owner}.{qualname}", obj
        if inspect.ismodule(obj):
            return obj.__name__, obj
        head, _, last = path.rpartition(".")
        try:
            parent = _import(head)
        except (ImportError, AttributeError, ValueError):
            return path, obj
        if isinstance(parent, type):  # an attribute: the class that defines it
            for base in parent.__mro__:
                if last in vars(base) or last in getattr(base, "__annotations__", {}):
                    return f"{base.__module__}.{base.__qualname__}.{last}", obj
        return path, obj
    return _imported_name(target, module)


@functools.cache
def _module_imports(module: str) -> dict[str, str]:
    """Every ``from X import Name`` of ``module``'s source, anywhere in it: name -> X.Name."""
    import ast

    try:
        source = inspect.getsource(importlib.import_module(module))
    except (ImportError, OSError, TypeError):
        return {}
    names = {}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module:
            for alias in node.names:
                names.setdefault(alias.asname or alias.name, f"{node.module}.{alias.name}")
    return names


def _imported_name(target: str, module: str | None) -> tuple[str, Any] | None:
    """``target`` as an import of ``module``'s source that runs only for type checkers or
    inside a function (``if TYPE_CHECKING: from matplotlib.axes import Axes``)."""
    if not module:
        return None
    first, _, rest = target.partition(".")
    name = _module_imports(module).get(first)
    if name is None:
        return None
    return name + (f".{rest}" if rest else ""), None


def _missing_reference(app, env, node, contnode):
    """Resolve a Python reference through the names its module imports. A reference to
    an object that exists but has no entry here (private, left out of ``__all__``, an
    instance attribute, or another library's: the build is offline) renders as code
    without a link; a name that does not exist stays a warning."""
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"]
    found = _canonical(target.lstrip("~."), node.get("py:module"), node.get("py:class"))
    if found is None:
        return None
    name, _ = found
    domain = env.get_domain("py")
    if name != target:
        for role in ("class", "func", "meth", "attr", "data", "mod", "exc", "obj"):
            retry = node.deepcopy()
            retry["reftarget"] = name
            retry["refspecific"] = False
            resolved = domain.resolve_xref(
                env, node["refdoc"], app.builder, role, name, retry, contnode
            )
            if resolved is not None:
                return resolved
    return contnode  # exists: private, outside __all__, or another library's (offline)


def _import(path: str) -> Any:
    """``module:attr`` or ``module.attr`` (the longest importable module prefix)."""
    if ":" in path:
        module, _, attr = path.partition(":")
        obj = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
        return obj
    parts = path.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for part in parts[k:]:
            obj = getattr(obj, part)
        return obj
    raise ImportError(path)


def docstring_sections(obj: Any) -> dict[str, list[str]]:
    """The docstring of ``obj`` by ``## `` section; the text before the first is ``""``."""
    sections: dict[str, list[str]] = {"": []}
    current = ""
    for line in inspect.cleandoc(obj.__doc__ or "").splitlines():
        heading = _HEADING.match(line)
        if heading and not heading.group(1):
            current = heading.group(2)
            sections[current] = []
        else:
            sections[current].append(line)
    return sections


class _MystDirective(SphinxDirective):
    """A directive whose output is MyST text parsed in place."""

    def parse_myst(self, text: list[str]) -> list[nodes.Node]:
        container = nodes.container()
        self.state.nested_parse(StringList(text), 0, container)
        return container.children

    def parse_rst(self, text: list[str], module: str | None, cls: str | None) -> list[nodes.Node]:
        """``text`` as reStructuredText, cross-references resolved in ``module.cls``."""
        context = self.env.ref_context
        saved = {k: context.get(k) for k in ("py:module", "py:class")}
        context["py:module"], context["py:class"] = module, cls
        try:
            return self.parse_myst(["```{eval-rst}", *text, "```"])
        finally:
            for key, value in saved.items():
                if value is None:
                    context.pop(key, None)
                else:
                    context[key] = value


class EnvDoc(_MystDirective):
    """``env-doc``: one section of a class docstring (``:section:``, default the intro)."""

    required_arguments = 1
    option_spec = {"section": directives.unchanged}  # noqa: RUF012

    def run(self) -> list[nodes.Node]:
        obj = _import(self.arguments[0])
        sections = docstring_sections(obj)
        name = self.options.get("section", "")
        if name not in sections:
            raise self.error(f"{self.arguments[0]} has no docstring section {name!r}")
        self.env.note_dependency(inspect.getsourcefile(obj))
        if inspect.ismodule(obj):
            module, cls = obj.__name__, None
        else:
            module, cls = obj.__module__, obj.__qualname__
        from sphinx.ext.napoleon.docstring import GoogleDocstring

        lines = docstring_to_rst(sections[name])
        lines = GoogleDocstring(lines, self.config, what="class", name=cls or module).lines()
        return self.parse_rst(lines, module, cls)


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|")


def _default(value: Any) -> str:
    if isinstance(value, range):
        return f"range({value.start}, {value.stop})"
    if isinstance(value, float) and value != 0 and (abs(value) >= 1e5 or abs(value) < 1e-3):
        return f"{value:.6g}"
    return repr(value)


class ConfigTable(_MystDirective):
    """``config-table``: the keys, defaults and docs of a schema (``module:NAME``)."""

    required_arguments = 1
    option_spec = {"base": directives.unchanged}  # noqa: RUF012

    def run(self) -> list[nodes.Node]:
        schema = _import(self.arguments[0])
        base = _import(self.options["base"]) if "base" in self.options else None
        self.env.note_dependency(inspect.getsourcefile(importlib.import_module("trav_env")))
        lines = ["| key | default | meaning |", "| --- | --- | --- |"]
        for key, option in schema.options.items():
            default = f"`{_default(option.default)}`"
            if base is not None and key not in base.options:
                default += " (new)"
            elif base is not None and base.options[key].default != option.default:
                default += f" (TravNav: `{_default(base.options[key].default)}`)"
            lines.append(f"| `{key}` | {_md_cell(default)} | {_md_cell(option.doc)} |")
        table = self.parse_myst(lines)
        for node in table:
            node["classes"].append("config-table")
            for t in node.findall(nodes.table):
                t["classes"].append("config-table")
        return table


class ResultsTable(_MystDirective):
    """``results-table``: a table of ``docs/results/FILE.json`` by a renderer of
    :mod:`results` (``:table:``, default the file's stem)."""

    required_arguments = 1
    option_spec = {"table": directives.unchanged, "path": directives.unchanged}  # noqa: RUF012

    def run(self) -> list[nodes.Node]:
        name = self.arguments[0]
        path = DOCS / self.options.get("path", f"results/{name}.json")
        if not path.exists():
            raise self.error(f"no results file {path.relative_to(DOCS)}")
        self.env.note_dependency(str(path))
        record = json.loads(path.read_text())
        renderer = self.options.get("table", name).replace("-", "_")
        try:
            header, rows, notes = getattr(results, renderer)(record)
        except AttributeError:
            raise self.error(f"no results renderer {renderer!r}") from None
        lines = results.markdown_table((header, rows, notes))
        lines += ["", *results.provenance(record, path.relative_to(DOCS.parent)), *notes]
        parsed = self.parse_myst(lines)
        for node in parsed:
            for table in node.findall(nodes.table):
                table["classes"].append("results-table")
        return parsed


class CliHelp(SphinxDirective):
    """``cli-help``: the ``--help`` text of a command (``trav-env plan``, ``trav-env bench
    planner``, ``trav-env``)."""

    required_arguments = 1
    final_argument_whitespace = True

    def run(self) -> list[nodes.Node]:
        import argparse
        import os

        from trav_env.training.cli import build_parser

        words = self.arguments[0].split()[1:]
        os.environ["COLUMNS"] = "92"  # argparse wraps at $COLUMNS
        parser = build_parser(words)
        for word in words:
            action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
            parser = action.choices[word]
        text = parser.format_help()
        return [nodes.literal_block(text, text, language="none")]


#: The packages of the API reference, and the modules of each left out of it.
API_PACKAGES = {
    "trav_env": ("trav_env.baselines", "trav_env.training", "trav_env._numba"),
    "trav_env.envs": (),
    "trav_env.baselines": (),
    "trav_env.baselines.scvx": (),
    "trav_env.training": ("trav_env.training.commands",),
}
#: The title of each package's page.
API_TITLES = {
    "trav_env": "Core: maps, spline, physics, scenarios, plans",
    "trav_env.envs": "Environments",
    "trav_env.baselines": "Baselines: planners and agents",
    "trav_env.baselines.scvx": "The SCvx planner",
    "trav_env.training": "Training, evaluation and datasets",
}


def _write_if_changed(path: Path, text: str) -> None:
    if not path.exists() or path.read_text() != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def public_modules(package: str) -> list[str]:
    """The modules of ``package`` in the API reference (no ``_private`` ones, no
    sub-packages: those have pages of their own)."""
    import pkgutil

    pkg = importlib.import_module(package)
    names = []
    for info in pkgutil.iter_modules(pkg.__path__):
        name = f"{package}.{info.name}"
        if info.name.startswith("_") or info.ispkg or name in API_PACKAGES[package]:
            continue
        names.append(name)
    return sorted(names)


def own_names(package: str) -> list[str]:
    """The names of ``package.__all__`` that its ``__init__`` defines (not re-exports,
    which are documented in their own modules)."""
    import ast

    pkg = importlib.import_module(package)
    tree = ast.parse(Path(pkg.__file__).read_text())
    defined = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            defined.add(node.name)
        elif isinstance(node, ast.Assign):
            defined.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            defined.add(node.target.id)
    return [name for name in getattr(pkg, "__all__", []) if name in defined]


def write_api_pages(app: Sphinx) -> None:
    """``docs/api/ref/``: a page per public module (autodoc) and one per package."""
    out = DOCS / "api" / "ref"
    wanted = set()
    for package, title in API_TITLES.items():
        modules = public_modules(package)
        own = own_names(package)
        page = [
            f"# {title}",
            "",
            "```{eval-rst}",
            f".. automodule:: {package}",
            f"   :members: {', '.join(own)}" if own else "   :no-members:",
            "```",
            "",
            "```{toctree}",
            ":maxdepth: 1",
            "",
            *modules,
            "```",
            "",
        ]
        _write_if_changed(out / f"{package}.md", "\n".join(page))
        wanted.add(f"{package}.md")
        for module in modules:
            text = "\n".join(
                [f"# {module}", "", "```{eval-rst}", f".. automodule:: {module}", "```", ""]
            )
            _write_if_changed(out / f"{module}.md", text)
            wanted.add(f"{module}.md")
    for stale in out.glob("*.md"):
        if stale.name not in wanted:
            stale.unlink()


def _patch_napoleon() -> None:
    """Napoleon reads an attribute docstring's first line ``text: more`` as ``type:
    description``; here a "type" with a space in it is prose, kept whole."""
    from sphinx.ext.napoleon.docstring import GoogleDocstring

    original = GoogleDocstring._consume_inline_attribute
    if getattr(original, "_travdocs", False):
        return

    def consume(self):
        line = self._lines.get(0) if len(self._lines) else None
        if isinstance(line, str):
            head, colon, _ = self._partition_field_on_colon(line)
            if colon and " " in head.strip():
                descs = [self._lines.next(), *self._dedent(self._consume_to_end())]
                return "", self.__class__(descs, self._config).lines()
        return original(self)

    consume._travdocs = True
    GoogleDocstring._consume_inline_attribute = consume


#: The README's results table is this file's ``headline`` table, between these markers.
#: The README's generated tables: start marker -> the function that makes the table's lines.
README_TABLES = {
    "<!-- headline table: docs/results/travnav_test200.json -->": lambda: results.headline(
        json.loads((DOCS / "results" / "travnav_test200.json").read_text())
    ),
    "<!-- seeds table: docs/results/seeds_*.json -->": results.seed_headline,
}
#: The end marker of every README table.
README_END = "<!-- end -->"


def readme_tables(text: str) -> str:
    """The README ``text`` with each table of :data:`README_TABLES` made anew from its JSON
    files; ValueError naming a missing marker."""
    for start, make in README_TABLES.items():
        if start not in text or README_END not in text.split(start, 1)[1]:
            raise ValueError(f"README.md has no table markers {start} ... {README_END}")
        head, rest = text.split(start, 1)
        tail = rest.split(README_END, 1)[1]
        table = results.markdown_table(make())
        text = "\n".join([head + start, *table, README_END]) + tail
    return text


def check_readme(app: Sphinx) -> None:
    """A warning (an error under ``-W``) when a README table is not its JSON's."""
    from sphinx.util import logging

    text = (DOCS.parent / "README.md").read_text()
    try:
        fresh = readme_tables(text)
    except ValueError as err:
        logging.getLogger(__name__).warning("%s", err)
        return
    if fresh != text:
        logging.getLogger(__name__).warning(
            "README.md: a generated table differs from its docs/results JSON; "
            "remake them: python docs/scripts/readme_table.py"
        )


def setup(app: Sphinx) -> dict[str, Any]:
    _patch_napoleon()
    app.connect("builder-inited", check_readme)
    app.connect("builder-inited", write_api_pages)
    app.add_directive("cli-help", CliHelp)
    app.add_directive("env-doc", EnvDoc)
    app.add_directive("config-table", ConfigTable)
    app.add_directive("results-table", ResultsTable)
    app.connect("autodoc-process-docstring", _process_docstring, priority=400)
    app.connect("missing-reference", _missing_reference)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
