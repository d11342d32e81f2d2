"""MkDocs hook: the API reference from fesd's docstrings, and the example gallery.

Registered in ``mkdocs.yml`` (``hooks:``). At build time it adds generated
pages to the site, so they cannot go stale:

* ``api/<module>.md`` for each module of `API_MODULES`: the module
  docstring, then every public name (the module's ``__all__``, and names
  that ``fesd`` re-exports from it): signatures and docstrings of classes
  (with their public methods and properties) and functions, value and
  ``#:`` comment of constants. The ``fesd`` page lists the top-level names
  with links to where they are documented.
* ``examples/<script>.md`` for each ``examples/*.py``: its docstring, the
  command that runs it and its source; ``examples/index.md`` lists them.

Docstrings are numpydoc: its sections become Markdown lists, RST literal
blocks (``::``, ``.. math::``) code blocks, double backticks code spans.
Only the standard library (`inspect`, `ast`) is used, and nothing here
needs MkDocs except `on_files`, so tests can call the renderers directly.
"""

from __future__ import annotations

import ast
import dataclasses
import html
import importlib
import inspect
import re
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES_DIR = ROOT / "examples"

# Document the fesd of this checkout, whatever else is installed.
if str(ROOT / "src") not in sys.path:
    sys.path.insert(0, str(ROOT / "src"))

#: Modules with an API page, in the order of the navigation.
API_MODULES = (
    "fesd",
    "fesd.model",
    "fesd.simulation",
    "fesd.optimal_control",
    "fesd.results",
    "fesd.status",
    "fesd.progress",
    "fesd.mpcc",
    "fesd.discretization",
    "fesd.reformulation",
    "fesd.rk",
    "fesd.plot",
    "fesd.reference",
    "fesd.systems",
    "fesd.gallery.ocp_examples",
    "fesd.simulation.sensitivity",
    "fesd.gallery.lecture",
    "fesd.contact",
    "fesd.contact.reference",
    "fesd.contact.plot",
)

#: Numpydoc sections whose entries are ``name : type`` plus a description.
LIST_SECTIONS = ("Parameters", "Other Parameters", "Attributes", "Returns", "Yields", "Raises")
#: Sections whose entries are types only unless written as ``name : type``.
TYPE_SECTIONS = ("Returns", "Yields", "Raises")
SECTIONS = (*LIST_SECTIONS, "Examples", "Notes", "References", "See Also", "Warnings")

#: Longest constant value shown in full.
MAX_VALUE_REPR = 240
#: Signatures longer than this are written one parameter per line.
MAX_SIGNATURE = 88

_CODE_SPAN = re.compile(r"(`+)(.+?)\1")
_ROLE = re.compile(r":(?:func|class|meth|mod|attr|data|obj|exc|math):`([^`]+)`")
_LIST_ITEM = re.compile(r"^(?:[*+-]|\d+\.) ")
#: Citation keys of docs/references.md and the anchors of their entries.
CITATIONS = {
    "FESD": "fesd",
    "HEAV": "heav",
    "MPCC": "mpcc",
    "MPECopt": "mpecopt",
    "Stewart 1990": "stewart-1990",
}
_CITATION = re.compile(r"\[(" + "|".join(map(re.escape, CITATIONS)) + r")((?: [^\]]*)?)\]")


# -- inline text --------------------------------------------------------------


def _inline(line: str) -> str:
    """RST inline markup to Markdown; ``<`` escaped outside code spans."""
    line = _ROLE.sub(r"`\1`", line)
    line = re.sub(r"``(.+?)``", r"`\1`", line)
    parts, last = [], 0
    for match in _CODE_SPAN.finditer(line):
        parts.append(_text(line[last : match.start()]))
        parts.append(match.group(0))
        last = match.end()
    parts.append(_text(line[last:]))
    return "".join(parts)


def _text(text: str) -> str:
    """Plain text: HTML-escaped, citation keys linked to the references page."""
    return _CITATION.sub(_cite, html.escape(text, quote=False))


def _cite(match: re.Match) -> str:
    # Generated pages sit one level below docs/ (api/, examples/).
    key, rest = match.group(1), match.group(2)
    return f"[\\[{key}{rest}\\]](../references.md#{CITATIONS[key]})"


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip(" "))


def _fence(lines: list[str], language: str) -> list[str]:
    body = inspect.cleandoc("\n".join(lines)).splitlines()
    return [f"```{language}", *body, "```"]


def text_block(lines: list[str]) -> str:
    """Free numpydoc/RST text (no section headers) as Markdown.

    Indented blocks after a blank line are code: Python after a paragraph
    ending in ``::``, plain text otherwise (formulas), except where they
    continue a list item. ``.. math::`` blocks are shown as text, and
    ``.. [KEY] text`` citations as paragraphs starting with ``[KEY]``.
    """
    out: list[str] = []
    i, in_list, previous, literal = 0, False, "", False
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if not stripped:
            out.append("")
            previous = ""
            i += 1
            continue
        math = stripped.startswith(".. math::")
        if math or (_indent(line) > 0 and previous == "" and (literal or not in_list)):
            start = i + 1 if math else i
            block, i = _indented_block(
                lines, start, _indent(lines[start]) if math else _indent(line)
            )
            if block:
                out.extend(_fence(block, "python" if literal else "text"))
            previous, literal = "block", False
            continue
        if stripped.startswith(".. ["):
            line = stripped = stripped[3:]
            if previous:
                out.append("")  # one paragraph per citation
        if _LIST_ITEM.match(stripped) and _indent(line) == 0:
            if previous and not in_list:
                out.append("")  # Markdown needs a blank line before a list
            in_list = True
        elif _indent(line) == 0 and previous == "":
            in_list = False
        text = _inline(line.rstrip())
        literal = text.endswith("::")
        if literal:
            text = text[:-1].rstrip(" :") + ":" if text[:-2].strip() else ""
        out.append(text)
        previous = text or "literal"
        i += 1
    return "\n".join(out).strip("\n")


def _indented_block(lines: list[str], start: int, indent: int) -> tuple[list[str], int]:
    """Lines from ``start`` indented by at least ``indent`` (blank lines inside kept)."""
    block, i = [], start
    indent = max(indent, 1)
    while i < len(lines) and (not lines[i].strip() or _indent(lines[i]) >= indent):
        block.append(lines[i])
        i += 1
    while block and not block[-1].strip():
        block.pop()
        i -= 1
    return block, i


# -- numpydoc sections --------------------------------------------------------


def _split_sections(lines: list[str]) -> list[tuple[str | None, list[str]]]:
    chunks: list[tuple[str | None, list[str]]] = [(None, [])]
    i = 0
    while i < len(lines):
        title = lines[i].strip()
        underline = lines[i + 1].strip() if i + 1 < len(lines) else ""
        if title in SECTIONS and re.fullmatch(r"-{3,}", underline):
            chunks.append((title, []))
            i += 2
            continue
        chunks[-1][1].append(lines[i])
        i += 1
    return chunks


def _entries(lines: list[str]) -> list[tuple[str, list[str]]]:
    """``(header, description lines)`` of a parameter-style section."""
    entries: list[tuple[str, list[str]]] = []
    for line in lines:
        if line.strip() and _indent(line) == 0:
            entries.append((line.strip(), []))
        elif entries:
            entries[-1][1].append(line)
    return entries


def _entry(header: str, description: list[str], section: str) -> str:
    if " : " in header:
        name, kind = header.split(" : ", 1)
    elif section in TYPE_SECTIONS:
        name, kind = "", header
    else:
        name, kind = header, ""
    kind = kind.replace("`", "")
    head = " ".join(
        part
        for part in (f"**`{name}`**" if name else "", f"(`{kind}`)" if kind and name else "")
        if part
    )
    if kind and not name:
        head = f"`{kind}`"
    body = text_block(inspect.cleandoc("\n".join(description)).splitlines())
    if not body:
        return f"- {head}"
    body_lines = body.splitlines()
    rest = [("    " + line) if line else "" for line in body_lines[1:]]
    if body_lines[0].startswith("```"):
        return "\n".join([f"- {head}", "", "    " + body_lines[0], *rest])
    return "\n".join([f"- {head} – {body_lines[0]}", *rest])


def _examples(lines: list[str]) -> str:
    groups: list[list[str]] = [[]]
    for line in lines:
        if line.strip():
            groups[-1].append(line)
        elif groups[-1]:
            groups.append([])
    out = []
    for group in filter(None, groups):
        if group[0].lstrip().startswith(">>>"):
            out.append("\n".join(_fence(group, "pycon")))
        else:
            out.append(text_block(group))
    return "\n\n".join(out)


def docstring_to_markdown(doc: str | None) -> str:
    """A numpydoc docstring as Markdown."""
    if not doc:
        return ""
    lines = inspect.cleandoc(doc).splitlines()
    out = []
    for title, body in _split_sections(lines):
        if title is None:
            text = text_block(body)
        elif title in LIST_SECTIONS:
            items = [_entry(h, d, title) for h, d in _entries(body)]
            text = f"**{title}**\n\n" + "\n".join(items)
        elif title == "Examples":
            text = "**Examples**\n\n" + _examples(body)
        else:
            text = f"**{title}**\n\n" + text_block(body)
        if text.strip():
            out.append(text)
    return "\n\n".join(out)


# -- objects ------------------------------------------------------------------


def _annotation(annotation: object) -> str:
    # With `from __future__ import annotations` they are strings already.
    return annotation if isinstance(annotation, str) else inspect.formatannotation(annotation)


def _param_text(param: inspect.Parameter) -> str:
    stars = {param.VAR_POSITIONAL: "*", param.VAR_KEYWORD: "**"}.get(param.kind, "")
    text = stars + param.name
    has_annotation = param.annotation is not param.empty
    if has_annotation:
        text += f": {_annotation(param.annotation)}"
    if param.default is not param.empty:
        text += (" = " if has_annotation else "=") + repr(param.default)
    return text


def _format_signature(prefix: str, name: str, signature: inspect.Signature) -> str:
    params = list(signature.parameters.values())
    texts: list[str] = []
    star_done = False
    for k, param in enumerate(params):
        if param.kind is param.KEYWORD_ONLY and not star_done:
            texts.append("*")
        if param.kind in (param.VAR_POSITIONAL, param.KEYWORD_ONLY):
            star_done = True
        texts.append(_param_text(param))
        is_last_positional = param.kind is param.POSITIONAL_ONLY and (
            k + 1 == len(params) or params[k + 1].kind is not param.POSITIONAL_ONLY
        )
        if is_last_positional:
            texts.append("/")
    ret = ""
    if signature.return_annotation is not inspect.Signature.empty and prefix != "class ":
        ret = f" -> {_annotation(signature.return_annotation)}"
    one_line = f"{prefix}{name}({', '.join(texts)}){ret}"
    if len(one_line) <= MAX_SIGNATURE:
        return one_line
    body = "".join(f"    {t},\n" for t in texts)
    return f"{prefix}{name}(\n{body}){ret}"


def _signature(obj: Callable, drop_first: bool = False) -> inspect.Signature | None:
    try:
        signature = inspect.signature(obj)
    except (TypeError, ValueError):
        return None
    if drop_first and signature.parameters:
        first = next(iter(signature.parameters))
        if first in ("self", "cls"):
            signature = signature.replace(parameters=list(signature.parameters.values())[1:])
    return signature


def _code(text: str) -> str:
    return f"```python\n{text}\n```"


def _heading(level: int, title: str, anchor: str) -> str:
    return f"{'#' * level} {title} {{#{anchor}}}"


def _constant_comments(module: ModuleType) -> dict[str, str]:
    """``#:`` comments above module-level assignments, in the module or its package."""
    files = [Path(module.__file__)] if getattr(module, "__file__", None) else []
    if files and files[0].name == "__init__.py":
        files += sorted(files[0].parent.glob("*.py"))
    comments: dict[str, str] = {}
    for path in files:
        source = path.read_text(encoding="utf-8")
        lines = source.splitlines()
        for node in ast.parse(source).body:
            targets = []
            if isinstance(node, ast.Assign):
                targets = [t.id for t in node.targets if isinstance(t, ast.Name)]
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                targets = [node.target.id]
            block = []
            k = node.lineno - 2
            while k >= 0 and lines[k].lstrip().startswith("#:"):
                block.insert(0, lines[k].lstrip()[2:].removeprefix(" "))
                k -= 1
            for target in targets:
                if block and target not in comments:
                    comments[target] = "\n".join(block)
    return comments


def _class_members(cls: type, anchor: str) -> list[str]:
    out = []
    for name, member in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(member, property) or type(member).__name__ == "cached_property":
            getter = member.fget if isinstance(member, property) else member.func
            signature = _signature(getter, drop_first=True)
            ret = ""
            if signature and signature.return_annotation is not inspect.Signature.empty:
                ret = f" -> {_annotation(signature.return_annotation)}"
            out.append(_heading(3, name, f"{anchor}.{name}"))
            out.append(_code(f"@property\n{name}{ret}"))
            out.append(docstring_to_markdown(inspect.getdoc(getter)))
            continue
        function = member
        prefix = ""
        if isinstance(member, staticmethod):
            function, prefix = member.__func__, "@staticmethod\n"
        elif isinstance(member, classmethod):
            function, prefix = member.__func__, "@classmethod\n"
        if not inspect.isfunction(function):
            continue
        signature = _signature(function, drop_first=not isinstance(member, staticmethod))
        out.append(_heading(3, f"{name}()", f"{anchor}.{name}"))
        if signature is not None:
            out.append(_code(prefix + _format_signature("", name, signature)))
        out.append(docstring_to_markdown(inspect.getdoc(function)))
    return [part for part in out if part]


def render_object(module_name: str, name: str, obj: object, comment: str = "") -> str:
    """One documented name of a module page."""
    anchor = f"{module_name}.{name}"
    if inspect.isclass(obj):
        parts = [_heading(2, name, anchor)]
        signature = _signature(obj)
        if signature is not None:
            parts.append(_code(_format_signature("class ", name, signature)))
        bases = [b for b in obj.__bases__ if b is not object]
        if bases:
            parts.append("Bases: " + ", ".join(f"`{b.__name__}`" for b in bases))
        if dataclasses.is_dataclass(obj) and obj.__dataclass_params__.frozen:
            parts.append("*Frozen dataclass.*")
        parts.append(docstring_to_markdown(obj.__doc__))
        parts.extend(_class_members(obj, anchor))
    elif callable(obj):
        parts = [_heading(2, f"{name}()", anchor)]
        signature = _signature(obj)
        if signature is not None:
            parts.append(_code(_format_signature("def ", name, signature)))
        parts.append(docstring_to_markdown(inspect.getdoc(obj)))
    else:
        value = repr(obj)
        if len(value) > MAX_VALUE_REPR:
            value = value[:MAX_VALUE_REPR] + " ..."
        parts = [_heading(2, name, anchor), _code(f"{name} = {value}")]
        if comment:
            parts.append(text_block(comment.splitlines()))
    return "\n\n".join(part for part in parts if part)


def documented_names(module_name: str) -> list[str]:
    """A module page's names: its ``__all__`` and what ``fesd`` re-exports from it."""
    module = importlib.import_module(module_name)
    names = list(getattr(module, "__all__", []))
    if module_name != "fesd":
        import fesd

        for name in fesd.__all__:
            obj = getattr(fesd, name)
            if getattr(obj, "__module__", None) == module_name and name not in names:
                names.append(name)
    return names


def where_documented(name: str) -> str | None:
    """The API module page (other than ``fesd``) that documents a top-level name."""
    for module_name in API_MODULES[1:]:
        if name in documented_names(module_name):
            return module_name
    return None


def _summary(doc: str | None) -> str:
    text = inspect.cleandoc(doc or "").split("\n\n")[0]
    return _inline(" ".join(text.split()))


def render_module(module_name: str) -> str:
    """The API page of a module."""
    module = importlib.import_module(module_name)
    parts = [f"# {module_name}", docstring_to_markdown(module.__doc__)]
    if module_name == "fesd":
        rows = ["| name | summary |", "| --- | --- |"]
        for name in sorted(module.__all__, key=str.lower):
            target = where_documented(name)
            if target is None:
                raise ValueError(f"{name}: re-exported by fesd but on no API page")
            link = f"[`{name}`]({target}.md#{target}.{name})"
            summary = _summary(getattr(module, name).__doc__).replace("|", "\\|")
            rows.append(f"| {link} | {summary} |")
        modules = [
            f"- [`{m}`]({m}.md) – {_summary(importlib.import_module(m).__doc__)}"
            for m in API_MODULES[1:]
        ]
        parts += ["## Top-level names", "\n".join(rows), "## Modules", "\n".join(modules)]
        return "\n\n".join(p for p in parts if p) + "\n"
    comments = _constant_comments(module)
    for name in documented_names(module_name):
        obj = getattr(module, name)
        parts.append(render_object(module_name, name, obj, comments.get(name, "")))
    return "\n\n".join(p for p in parts if p) + "\n"


# -- examples -----------------------------------------------------------------


def example_scripts() -> list[Path]:
    return sorted(EXAMPLES_DIR.glob("*.py"))


def render_example(path: Path) -> str:
    """The gallery page of one example script."""
    source = path.read_text(encoding="utf-8")
    doc = ast.get_docstring(ast.parse(source)) or ""
    lines = doc.splitlines()
    run = [line for line in lines if line.startswith("Run:")]
    body = [line for line in lines[1:] if not line.startswith("Run:")]
    command = run[0][len("Run:") :].strip() if run else f"python examples/{path.name}"
    parts = [
        f"# {path.stem}",
        _inline(lines[0]) if lines else "",
        text_block(body),
        "## Run",
        f"```bash\n{command}\n```",
        f"## Source: `examples/{path.name}`",
        f"```python\n{source.rstrip()}\n```",
    ]
    return "\n\n".join(p for p in parts if p) + "\n"


def render_example_index() -> str:
    rows = ["| example | what it shows |", "| --- | --- |"]
    for path in example_scripts():
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
        summary = _summary(doc).replace("|", "\\|")
        rows.append(f"| [{path.stem}]({path.stem}.md) | {summary} |")
    intro = (
        "Scripts in the repository's `examples/` folder; each page shows what it "
        "does, how to run it and its source. Run them from the repository root."
    )
    return "\n\n".join(["# Examples", intro, "\n".join(rows)]) + "\n"


def generated_pages() -> dict[str, str]:
    """Every generated page: its path below ``docs/`` and its Markdown."""
    pages = {f"api/{name}.md": render_module(name) for name in API_MODULES}
    pages["examples/index.md"] = render_example_index()
    for path in example_scripts():
        pages[f"examples/{path.stem}.md"] = render_example(path)
    return pages


# -- the MkDocs event ---------------------------------------------------------


def on_files(files, config):  # noqa: ANN001, ANN201 - MkDocs' hook signature
    from mkdocs.structure.files import File

    for src_uri, content in generated_pages().items():
        files.append(File.generated(config, src_uri, content=content))
    return files
