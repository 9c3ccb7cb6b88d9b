"""The documentation: the generated parameter tables of docs/nodes.md match the nodes'
descriptors, no Markdown file links outside the repository, and the links of README.md and
docs/*.md lead to files (and headings) that exist."""

from __future__ import annotations

import importlib
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

from ros_harness import next_domain_id, ros_env

ROOT = Path(__file__).resolve().parents[1]
GENERATOR = ROOT / "tools" / "gen_nodes_doc.py"
#: Not the repository's own Markdown: environments, build output, scratch runs.
SKIP_DIRS = {"build", "install", "log", "out", "node_modules", "__pycache__"}

FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1", re.S)
INLINE_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]*)>?(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE_DEF = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.M)
HTML_LINK = re.compile(r"""(?:href|src)\s*=\s*["']([^"']+)["']""", re.I)
EXTERNAL = re.compile(r"^[a-z][a-z0-9+.-]*:", re.I)  # https:, mailto:, ...


def markdown_files() -> list[Path]:
    found = []
    for folder, dirs, files in os.walk(ROOT):
        dirs[:] = [d for d in dirs if d not in SKIP_DIRS and not d.startswith(".")]  # .venv, install/, ...
        found += [Path(folder) / f for f in files if f.endswith(".md")]
    return sorted(found)


def link_targets(text: str) -> list[str]:
    """Every link target of a Markdown text (inline, reference definitions, HTML href/src),
    code blocks and code spans left out."""
    text = CODE_SPAN.sub("", FENCE.sub("", text))
    return INLINE_LINK.findall(text) + REFERENCE_DEF.findall(text) + HTML_LINK.findall(text)


def local_targets(path: Path) -> list[tuple[str, Path, str]]:
    """(target as written, the file it resolves to, its #fragment) of each link that is a
    path, not a URL and not a bare #fragment."""
    out = []
    for target in link_targets(path.read_text(encoding="utf-8")):
        if not target or target.startswith("#") or EXTERNAL.match(target):
            continue
        file_part, _, fragment = target.partition("#")
        base = ROOT if file_part.startswith("/") else path.parent
        out.append((target, (base / file_part.lstrip("/")).resolve(), fragment))
    return out


def heading_anchors(path: Path) -> set[str]:
    """GitHub's anchors for the headings of a Markdown file (lowercase; punctuation but - and
    _ dropped; spaces to -; repeats numbered -1, -2, ...)."""
    anchors: set[str] = set()
    text = FENCE.sub("", path.read_text(encoding="utf-8"))
    for heading in re.findall(r"^#{1,6}\s+(.*?)\s*#*\s*$", text, re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.replace("`", "").lower()).replace(" ", "-")
        candidate, k = slug, 0
        while candidate in anchors:
            k += 1
            candidate = f"{slug}-{k}"
        anchors.add(candidate)
    return anchors


def test_the_link_scanner_finds_the_links_it_must_and_none_in_code():
    text = (
        "See [model](docs/model.md#the-twist), ![plot](out/x.png), [web](https://ros.org), "
        '[t](a.md "title").\n\n[ref]: ../elsewhere/notes.md\n<a href="b.md">b</a>\n'
        "`[not](code.md)`\n```\n[not](fenced.md)\n```\n"
    )
    assert link_targets(text) == [
        "docs/model.md#the-twist",
        "out/x.png",
        "https://ros.org",
        "a.md",
        "../elsewhere/notes.md",
        "b.md",
    ]


def test_no_markdown_file_links_outside_the_repository():
    outside = []
    for path in markdown_files():
        for target, resolved, _ in local_targets(path):
            if not resolved.is_relative_to(ROOT):
                outside.append(f"{path.relative_to(ROOT)}: {target}")
    assert not outside, "links that leave the repository:\n" + "\n".join(outside)


def test_every_relative_link_of_the_readme_and_docs_leads_somewhere():
    docs = _docs()
    assert len(docs) > 1, "docs/ holds no Markdown"
    broken = []
    for path in docs:
        for target, resolved, fragment in local_targets(path):
            if not resolved.exists():
                broken.append(f"{path.relative_to(ROOT)}: {target} (no such file)")
            elif fragment and resolved.suffix == ".md" and fragment not in heading_anchors(resolved):
                broken.append(f"{path.relative_to(ROOT)}: {target} (no such heading)")
        for fragment in re.findall(r"\]\(#([^)\s]+)\)", CODE_SPAN.sub("", FENCE.sub("", path.read_text()))):
            if fragment not in heading_anchors(path):
                broken.append(f"{path.relative_to(ROOT)}: #{fragment} (no such heading)")
    assert not broken, "broken links:\n" + "\n".join(broken)


def _docs() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _resolves(dotted: str) -> bool:
    """Whether ``dotted`` (cctm_model.a.b.c) names a module or an attribute of one."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)  # the old module paths
                obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for name in parts[k:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


def test_the_modules_methods_files_and_tests_the_docs_name_exist():
    from cctm_model import ArmModel

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # RankDeficiencyWarning of nothing here; be safe
        arms = [
            ArmModel.from_yaml(ROOT / "config/arms" / f)
            for f in ("helical_50mm.yaml", "two_section_spatial.yaml")
        ]
    missing = []
    # mutation.md names mutants and the tests that kill them: make mutate's runs judge it.
    for path in [p for p in _docs() if p.name != "mutation.md"]:
        text = path.read_text(encoding="utf-8")
        for dotted in sorted(set(re.findall(r"\bcctm_model(?:\.\w+)+", text))):
            if not _resolves(dotted):
                missing.append(f"{path.relative_to(ROOT)}: {dotted}")
        for name in sorted(set(re.findall(r"(?<![\w/-])(?:arm|ArmModel)\.([A-Za-z_]\w*)", text))):
            if not any(hasattr(arm, name) for arm in arms):
                missing.append(f"{path.relative_to(ROOT)}: arm.{name}")
        for rel in sorted(
            set(re.findall(r"(?<![\w/.-])((?:bags|bench|docs|src|tests|tools)/[\w./-]*)", text))
        ):
            if not (ROOT / rel.rstrip(".")).exists():
                missing.append(f"{path.relative_to(ROOT)}: {rel}")
        for file, test in sorted(set(re.findall(r"(test_\w+\.py)::(test_\w+)", text))):
            homes = [f for f in (ROOT / "tests").rglob(file) if re.search(rf"def {test}\b", f.read_text())]
            if not homes:
                missing.append(f"{path.relative_to(ROOT)}: {file}::{test}")
    assert not missing, "named in the docs but not in the code:\n" + "\n".join(missing)


def test_api_md_covers_every_public_name_of_cctm_model():
    import cctm_model

    text = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    undocumented = [n for n in cctm_model.__all__ if not re.search(rf"\b{re.escape(n)}\b", text)]
    assert not undocumented, f"public names of cctm_model that docs/api.md does not name: {undocumented}"


def test_the_readme_python_example_runs():
    blocks = re.findall(
        r"^```python\n(.*?)^```", (ROOT / "README.md").read_text(encoding="utf-8"), re.S | re.M
    )
    assert blocks, "README.md has no python example"
    result = subprocess.run(
        [sys.executable, "-W", "error::DeprecationWarning", "-c", blocks[0]],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "True" in result.stdout  # the loaded flag and the pose target's feasibility


def _generator(*args: str, domain_id: int) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(GENERATOR), "--domain-id", str(domain_id), *args],
        cwd=ROOT,
        env=ros_env(domain_id),
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_the_parameter_tables_of_docs_nodes_md_are_up_to_date():
    result = _generator("--check", domain_id=next_domain_id())
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_check_names_the_stale_table_and_a_rewrite_restores_it(tmp_path):
    # A copy brought up to date first, so that only the row taken out below makes it stale
    # (whatever the state of docs/nodes.md itself, which the test above judges).
    copy = tmp_path / "nodes.md"
    copy.write_text((ROOT / "docs" / "nodes.md").read_text(encoding="utf-8"), encoding="utf-8")
    domain_id = next_domain_id()
    assert _generator("--doc", str(copy), domain_id=domain_id).returncode == 0
    text = copy.read_text(encoding="utf-8")
    row = re.search(r"^\| `stale_timeout` \|.*\n", text, re.M)
    assert row is not None, "model_node's table has no stale_timeout row"
    copy.write_text(text[: row.start()] + text[row.end() :], encoding="utf-8")

    check = _generator("--check", "--doc", str(copy), domain_id=domain_id)
    assert check.returncode == 1
    assert "model_node" in check.stderr and "inverse_node" not in check.stderr
    rewrite = _generator("--doc", str(copy), domain_id=domain_id)
    assert rewrite.returncode == 0, rewrite.stderr
    assert copy.read_text(encoding="utf-8") == text
