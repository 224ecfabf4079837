"""Every fact the docs and the code cite lives in the repo: no doc, comment or shipped file
cites a document that is not in it (the design notes, `DESIGN §`, `airframe-notes`,
`mavlink-notes`, issue numbers), and every repo path the docs name (backticked, or a link target)
exists. Reads files only; needs no binary.

While `REFS-LEFT.md` exists, the references it lists (`path:line: old -> new`, in files being
edited elsewhere) are allowed in those files; applying them and deleting it empties the list."""

import pathlib
import re

REPO = pathlib.Path(__file__).resolve().parents[2]

# Citations of documents outside the repo.
OUTSIDE = [
    re.compile(r"\bDESIGN(\.md)? §"),
    re.compile(r"\b(airframe|mavlink|hardware|web-view)-notes\b"),
    re.compile(r"\bseed-paper\b"),
    re.compile(r"\banchors\.md\b"),
    re.compile(r"\bissues? #?\d+", re.IGNORECASE),
    re.compile(r"\bthe (\w+ )?issue's\b", re.IGNORECASE),
    re.compile(r"\bcontroller issue\b", re.IGNORECASE),
]

SKIP_DIRS = {".git", "target", ".venv", "node_modules", "__pycache__", ".pytest_cache"}
SOURCE_SUFFIXES = {".rs", ".py", ".toml", ".sh", ".md"}
# This file names the patterns it forbids; REFS-LEFT.md lists the ones left to apply.
SELF = {pathlib.Path(__file__).resolve(), (REPO / "REFS-LEFT.md").resolve()}


def repo_files():
    for path in REPO.rglob("*"):
        rel = path.relative_to(REPO)
        if any(part in SKIP_DIRS for part in rel.parts):
            continue
        if path.is_file():
            yield path


def allowed_left():
    """(path, old text) pairs of REFS-LEFT.md, while it exists."""
    left = REPO / "REFS-LEFT.md"
    pairs = []
    if left.exists():
        for line in left.read_text().splitlines():
            m = re.match(r"^([\w./-]+):\d+: (.+?) -> ", line)
            if m:
                pairs.append((m.group(1), m.group(2)))
    return pairs


def outside_citations():
    left = allowed_left()
    found = []
    for path in repo_files():
        if path.suffix not in SOURCE_SUFFIXES and path.name != ".ci":
            continue
        if path.resolve() in SELF:
            continue
        rel = path.relative_to(REPO).as_posix()
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            for pattern in OUTSIDE:
                m = pattern.search(line)
                if m is None:
                    continue
                if any(rel == p and old in line for p, old in left):
                    continue
                found.append(f"{rel}:{n}: {m.group(0)!r} in: {line.strip()[:120]}")
    return found


def test_nothing_cites_a_document_outside_the_repo():
    found = outside_citations()
    assert not found, "cite docs/ instead (docs/design.md has the design notes):\n" + "\n".join(found)


def test_the_check_sees_each_kind_of_outside_citation():
    for line in ["(DESIGN §4)", "airframe-notes §1", "mavlink-notes §2.6", "issue 3's bounds",
                 "(issue 13 item 7)", "the controller issue's bounds"]:
        assert any(p.search(line) for p in OUTSIDE), line
    for line in ["docs/design.md §4", "a known limitation", "`docs/scenarios.md`"]:
        assert not any(p.search(line) for p in OUTSIDE), line


# Backticked spans and link targets that look like paths inside the repo.
BACKTICK = re.compile(r"`([^`\n]+)`")
LINK = re.compile(r"\]\(([^)\s#]+)(#[^)]*)?\)")
PATHLIKE = re.compile(r"^[\w.\-*/{},]+$")
FILE_SUFFIX = re.compile(r"\.(rs|md|toml|py|sh)$")
# Bare names checked (others, as `mavutil.py`, may be other projects' files).
BARE_FILE = re.compile(r"\.(rs|md|toml)$")


def _all_rel_paths():
    paths = set()
    for path in repo_files():
        rel = path.relative_to(REPO).as_posix()
        paths.add(rel)
        parts = rel.split("/")
        for i in range(1, len(parts)):
            paths.add("/".join(parts[:i]) + "/")
    return paths


def _expand_braces(span):
    m = re.search(r"\{([^{}]*)\}", span)
    if not m:
        return [span]
    out = []
    for alt in m.group(1).split(","):
        out += _expand_braces(span[: m.start()] + alt + span[m.end():])
    return out


def _exists(candidate, paths, top):
    """A repo path from the root, or (when its first part is not a top-level entry) the tail
    of one, as `mav/pilot.rs` for `autopilot-core/src/mav/pilot.rs`."""
    want_dir = candidate.endswith("/")
    c = candidate.rstrip("/")
    if "*" in c:
        rx = re.compile("^(.*/)?" + re.escape(c).replace(r"\*", "[^/]*") + "$")
        return any(rx.match(p.rstrip("/")) for p in paths)
    first = c.split("/")[0]
    if first in top:
        return (c + "/" in paths) if want_dir else (c in paths or c + "/" in paths)
    return any(p.rstrip("/") == c or p.rstrip("/").endswith("/" + c) for p in paths)


def cited_paths(text, top):
    spans = [m.group(1) for m in BACKTICK.finditer(text)] + [m.group(1) for m in LINK.finditer(text)]
    for span in spans:
        span = span.split("::")[0].strip()
        if span.startswith(("http", "/", "~", ".")) and not span.startswith(("./", ".ci/")):
            continue
        span = span.removeprefix("./")
        if not PATHLIKE.match(span):
            continue
        if span.startswith("target/"):
            continue  # build output, not in the repo
        first = span.split("/")[0]
        if "/" in span:
            # A path: ends in a file name or a folder, or starts at a top-level entry
            # (`1/frame_rate`, `b/g`, `Kd/Kp` are formulas, not paths).
            if FILE_SUFFIX.search(span) or span.endswith("/") or first in top:
                yield span
        elif BARE_FILE.search(span):
            yield span  # a file of ours by its name alone (`spool.rs`)


def missing_paths():
    paths = _all_rel_paths()
    top = {p.split("/")[0] for p in paths}
    docs = sorted((REPO / "docs").glob("*.md")) + [REPO / "README.md"]
    missing = []
    for doc in docs:
        base = doc.parent.relative_to(REPO).as_posix()
        for span in cited_paths(doc.read_text(), top):
            for candidate in _expand_braces(span):
                ok = _exists(candidate, paths, top)
                if not ok and base not in ("", "."):
                    # A link relative to the document's own folder.
                    ok = _exists(f"{base}/{candidate}", paths, top)
                if not ok:
                    missing.append(f"{doc.relative_to(REPO)}: `{span}`")
    return missing


def test_every_repo_path_the_docs_name_exists():
    missing = missing_paths()
    assert not missing, "paths named in the docs that are not in the repo:\n" + "\n".join(missing)


# `docs/design.md §N` (also "`docs/design.md` §N, §M") must name a section that exists.
DESIGN_REF = re.compile(r"design\.md`?,? ((?:§\d+(?:, )?)+)")


def test_every_design_section_cited_exists():
    design = (REPO / "docs" / "design.md").read_text()
    sections = {int(n) for n in re.findall(r"^## (\d+)\.", design, re.MULTILINE)}
    bad = []
    for path in repo_files():
        if path.suffix not in SOURCE_SUFFIXES or path.resolve() in SELF:
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            for m in DESIGN_REF.finditer(line):
                for sec in re.findall(r"§(\d+)", m.group(1)):
                    if int(sec) not in sections:
                        bad.append(f"{path.relative_to(REPO)}:{n}: §{sec}")
    assert sections, "docs/design.md has numbered sections"
    assert not bad, "docs/design.md has no such section:\n" + "\n".join(bad)
