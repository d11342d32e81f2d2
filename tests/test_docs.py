"""The documentation's generated pages (docs/hooks/fesd_docs.py) and its navigation.

The hook needs no MkDocs to render, so its output is checked here; CI also
builds the whole site with ``mkdocs build --strict`` (broken links and
anchors, pages outside the navigation are errors there).
"""

from __future__ import annotations

import importlib
import importlib.util
import re
from pathlib import Path

import pytest

import fesd

ROOT = Path(__file__).resolve().parents[1]


def _load_hook():
    spec = importlib.util.spec_from_file_location("fesd_docs", ROOT / "docs/hooks/fesd_docs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


hook = _load_hook()
PAGES = hook.generated_pages()


def _anchors(markdown: str) -> set[str]:
    return set(re.findall(r"^#+ .* \{#([\w.]+)\}$", markdown, re.M))


@pytest.mark.parametrize("module_name", hook.API_MODULES[1:])
def test_every_public_name_has_an_entry_on_its_module_page(module_name: str) -> None:
    module = importlib.import_module(module_name)
    page = PAGES[f"api/{module_name}.md"]
    assert page.startswith(f"# {module_name}\n")
    anchors = _anchors(page)
    for name in module.__all__:
        assert f"{module_name}.{name}" in anchors, name


def test_the_top_level_page_links_every_name_to_an_existing_anchor() -> None:
    page = PAGES["api/fesd.md"]
    links = dict(re.findall(r"\[`(\w+)`\]\((fesd[\w.]*\.md#[\w.]+)\)", page))
    assert set(links) == set(fesd.__all__)
    for target in links.values():
        file, anchor = target.split("#")
        assert anchor in _anchors(PAGES[f"api/{file}"]), target


def test_every_fesd_module_with_public_names_has_a_page() -> None:
    # Modules users reach: the package's own and the lazily loaded ones.
    # The gallery is a folder of modules, each with its page.
    public = {"fesd", *(f"fesd.{name}" for name in fesd.LAZY_SUBMODULES if name != "gallery")}
    public |= {"fesd.gallery.ocp_examples", "fesd.gallery.lecture"}
    public |= {f"fesd.{n}" for n in ("model", "simulation", "optimal_control", "results", "mpcc")}
    public |= {"fesd.rk"}
    assert public <= set(hook.API_MODULES)


def test_numpydoc_becomes_markdown() -> None:
    doc = """Summary with ``code`` and a <tag>, see [FESD (31)].

    Written as::

        model = f(x)

    .. math::

        a = b

    An indented formula:

        y = 2 x

    Parameters
    ----------
    x : SX, shape (n,)
        The states.
    n_steps : int

    Returns
    -------
    SimResult
        The result.
    """
    markdown = hook.docstring_to_markdown(doc)
    assert markdown.splitlines()[0] == (
        "Summary with `code` and a &lt;tag&gt;, see [\\[FESD (31)\\]](../references.md#fesd)."
    )
    assert "Written as:\n\n```python\nmodel = f(x)\n```" in markdown
    assert "```text\na = b\n```" in markdown
    assert "An indented formula:\n\n```text\ny = 2 x\n```" in markdown
    assert "**Parameters**\n\n- **`x`** (`SX, shape (n,)`) – The states.\n- **`n_steps`**" in (
        markdown
    )
    assert "**Returns**\n\n- `SimResult` – The result." in markdown


def test_signatures_show_annotations_and_defaults() -> None:
    page = PAGES["api/fesd.simulation.md"]
    assert "def simulate(\n    model: FilippovModel,\n    x0,\n" in page
    assert "    *,\n    u=None,\n" in page
    assert "    **options,\n) -> SimResult" in page


def test_constants_show_value_and_comment() -> None:
    page = PAGES["api/fesd.rk.md"]
    assert "```python\nSCHEMES = ('gauss_legendre', 'radau_iia'," in page
    assert "Names accepted by `tableau`." in page


def test_generated_pages_cite_by_link() -> None:
    for name, page in PAGES.items():
        prose = re.sub(r"^```.*?^```", "", page, flags=re.M | re.S)
        prose = re.sub(r"`[^`]*`", "", prose)
        assert not re.findall(r"(?<!\\)\[FESD[ \]]", prose), name


def test_example_pages_show_source_and_command() -> None:
    scripts = sorted((ROOT / "examples").glob("*.py"))
    assert scripts
    index = PAGES["examples/index.md"]
    for script in scripts:
        page = PAGES[f"examples/{script.stem}.md"]
        assert script.read_text(encoding="utf-8").rstrip() in page
        assert f"```bash\npython examples/{script.name}" in page
        assert f"]({script.stem}.md)" in index


def test_navigation_lists_every_page_once() -> None:
    config = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    nav = config[config.index("\nnav:") :]
    listed = re.findall(r"(?:- |: )([\w./-]+\.md)$", nav, re.M)
    written = {
        str(p.relative_to(ROOT / "docs"))
        for p in (ROOT / "docs").rglob("*.md")
        if "hooks" not in p.parts
    }
    assert sorted(listed) == sorted(written | set(PAGES))


def _summary_mentions() -> list[tuple[str, str]]:
    """Each mention of ``summary()`` in the README and the docs, with the text after it
    up to the end of its sentence (whitespace joined)."""
    files = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    out = []
    for path in files:
        text = " ".join(path.read_text(encoding="utf-8").split())
        for m in re.finditer(r"summary\(\)`", text):
            out.append((path.name, re.split(r"(?<=[.;])\s", text[m.end() :], maxsplit=1)[0]))
    return out


def test_summary_is_documented_as_what_it_does() -> None:
    # Issue 20 item 14: the docs said summary() prints a table; it returns one.
    mentions = _summary_mentions()
    assert len(mentions) >= 3  # README, the simulate and OCP guides
    for name, sentence in mentions:
        assert "returns" in sentence and "string" in sentence, (name, sentence)
        assert not re.match(r"\s*prints\b", sentence), (name, sentence)
    for result_type in (fesd.SimResult, fesd.OcpResult):
        doc = result_type.summary.__doc__ or ""
        assert re.search(r"Returns\s+-+\s+str\b", doc), result_type.__name__
        assert "nothing is printed" in " ".join(doc.split()), result_type.__name__
