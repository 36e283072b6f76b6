"""The docs can't drift from the code: every `--flag` that README.md and docs/*.md name is a flag
of one of the project's command lines, every file they link exists, the README lists every doc,
the numbers it quotes for the demo run are the ones the run produces, and the code's citations
point to sections of docs/REFERENCES.md. Reads source and text only (no JAX compile)."""
import ast
import dataclasses
import glob
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = ["README.md"] + sorted(os.path.relpath(p, ROOT) for p in glob.glob(os.path.join(ROOT, "docs", "*.md")))
FLAG = re.compile(r"(?<![\w-])--(\[no-\])?([a-z][a-z0-9_-]*[a-z0-9])")

# flags of other programs that the docs show in commands, and why each is there
THIRD_PARTY = {
    "--maxprocesses": "pytest-xdist",
    "--logdir": "tensorboard",
    **{f: "pip" for f in ("--no-index", "--no-deps", "--no-compile", "--no-cache-dir", "--upgrade", "--target")},
    "--unfused": "benchmarks.steps_per_sec at commit 627a688, rerun after its git checkout (PERFORMANCE.md)",
}


def _read(rel):
    with open(os.path.join(ROOT, rel), encoding="utf-8") as f:
        return f.read()


def cli_flags() -> set:
    """Every option string of every project command line: each string that is a whole `--flag`
    among the arguments of a call in experiments/, benchmarks/ and jaxskills/ (`add_argument`,
    its aliases and helpers that take (flag, type, help) rows; the --no- forms where the call
    passes BooleanOptionalAction), the Config fields that `experiments.common.build_parser`
    turns into flags, and --help."""
    from jaxskills.train.config import Config

    out = {"--help"}
    whole = re.compile(r"--[a-z][a-z0-9-]*[a-z0-9]")
    files = [p for d in ("experiments", "benchmarks", "jaxskills")
             for p in glob.glob(os.path.join(ROOT, d, "**", "*.py"), recursive=True)]
    for path in files:
        for node in ast.walk(ast.parse(open(path, encoding="utf-8").read())):
            if not isinstance(node, ast.Call):
                continue
            names = [c.value for a in node.args for c in ast.walk(a)
                     if isinstance(c, ast.Constant) and isinstance(c.value, str) and whole.fullmatch(c.value)]
            out |= set(names)
            if any(k.arg == "action" and getattr(k.value, "attr", None) == "BooleanOptionalAction"
                   for k in node.keywords):
                out |= {"--no-" + n[2:] for n in names}
    for f in dataclasses.fields(Config):
        flag = "--" + f.name.replace("_", "-")
        out.add(flag)
        if f.type in ("bool", "Optional[bool]", bool):
            out.add("--no-" + flag[2:])
    return out


def unknown_flags(text: str, known: set) -> list:
    """The `--flags` in text that no project command line has and no allowlist explains. A
    retired flag (`train/migrate.py`) may appear only in a paragraph that says it is refused."""
    from jaxskills.train.migrate import RETIRED_FLAGS

    bad = []
    # paragraphs: blank-line separated, and each list item or table row on its own
    for para in re.split(r"\n\s*\n|\n(?=\s*[-|] )", text):
        for m in FLAG.finditer(para):
            flags = ["--" + m.group(2)] + (["--no-" + m.group(2)] if m.group(1) else [])
            for flag in flags:
                if flag in known or flag in THIRD_PARTY or flag.startswith("--xla_"):
                    continue
                if flag in RETIRED_FLAGS and "refused" in para:
                    continue
                bad.append(flag)
    return bad


def test_every_flag_the_docs_name_is_a_flag_of_a_project_cli():
    known = cli_flags()
    assert {"--schedule", "--resume", "--budget", "--suite", "--from", "--seed-index", "--no-checkpoint-buffer"} <= known
    bad = {doc: unknown_flags(_read(doc), known) for doc in DOCS}
    assert not {d: b for d, b in bad.items() if b}, bad


def test_the_flag_check_catches_a_flag_no_cli_has():
    known = cli_flags()
    text = ("Run it with `--num-envs 8 --overlap --no-such-flag`.\n\n"
            "- `--interleave` is refused in one line naming `--schedule`.\n"
            "- `--no-interleave` trains the substeps apart.\n"
            "| `--[no-]checkpoint-buffer` | `--[no-]fancy` |\n")
    assert unknown_flags(text, known) == ["--overlap", "--no-such-flag", "--no-interleave", "--fancy", "--no-fancy"]


def _links(doc: str):
    """(target, resolved path) of each relative markdown link or image in doc."""
    base = os.path.dirname(os.path.join(ROOT, doc))
    for target in re.findall(r"\]\(([^)\s]+)\)", _read(doc)):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        yield target, os.path.normpath(os.path.join(base, target.split("#")[0]))


def test_every_file_the_docs_link_exists_and_the_readme_lists_every_doc():
    missing = [(doc, t) for doc in DOCS for t, path in _links(doc) if not os.path.exists(path)]
    assert not missing, missing
    readme = _read("README.md")
    named = set(re.findall(r"\bdocs/[\w./-]*\w", readme))  # docs/X.md named in the text, linked or not
    assert not [n for n in named if not os.path.exists(os.path.join(ROOT, n))], named
    listing = readme[readme.index("\ndocs/ "):].split("```")[0]  # the docs/ entry of "What is inside"
    unlisted = [d for d in DOCS[1:] if os.path.basename(d) not in listing]
    assert not unlisted, f"README's docs/ list leaves out {unlisted}"
    assert {"STUDY.md", "URLB.md", "REFERENCES.md"} <= {os.path.basename(d) for d in DOCS}


def test_the_link_check_catches_a_missing_file(tmp_path, monkeypatch):
    import tests.test_docs as me

    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "A.md").write_text("see [B](B.md), [site](https://example.org), [top](#top), ![i](img/x.png)")
    (tmp_path / "docs" / "B.md").write_text("")
    monkeypatch.setattr(me, "ROOT", str(tmp_path))
    assert [t for t, p in me._links("docs/A.md") if not os.path.exists(p)] == ["img/x.png"]


def demo_env_steps(env="halfcheetah") -> int:
    """The env steps a fresh `python -m experiments.diayn_<env>` (the `demo` preset) trains:
    --total-steps rounded up to whole logging intervals past the buffer's fill-up, as
    `loop.train` plans it (the sizes alone decide it, so a test env stands in for the env)."""
    import tests.conftest  # noqa: F401 (registers the test envs)
    from jaxskills.train.config import make_config
    from jaxskills.train.trainer import Trainer

    cfg = dataclasses.replace(make_config("demo", env), env="test_point_goal")
    tr = Trainer(cfg)
    return (tr.fill_iters + tr.num_chunks * tr.iters_per_chunk) * cfg.num_envs


def test_the_readme_quotes_the_demo_runs_env_steps_beside_its_command():
    n = demo_env_steps()
    assert n == 53_184  # 50k rounded up: 62 fill-up iterations, then 16 intervals of 100, at 32 envs
    lines = [line for line in _read("README.md").splitlines() if f"{n:,}" in line]
    assert lines and all("experiments.diayn_halfcheetah" in line for line in lines), lines
    for stale in ("51.2k", "51k env steps", "51k-step"):
        assert stale not in _read("README.md"), stale


def test_the_codes_citations_point_to_sections_of_docs_references():
    sections = set(re.findall(r"(?m)^## (\d+)\.", _read("docs/REFERENCES.md")))
    assert sections >= {"1", "2", "3"}
    cited, bare = [], []
    files = [p for d in ("experiments", "benchmarks", "jaxskills")
             for p in glob.glob(os.path.join(ROOT, d, "**", "*.py"), recursive=True)]
    for path in files + [os.path.join(ROOT, d) for d in DOCS]:
        text = open(path, encoding="utf-8").read().replace("\n", " ")
        cited += [(os.path.relpath(path, ROOT), n) for n in re.findall(r"REFERENCES\.md\s+§(\d+)", text)]
        bare += [os.path.relpath(path, ROOT) for _ in re.findall(r"REFERENCES\s+§", text)]
    assert cited and not bare, bare
    assert not [c for c in cited if c[1] not in sections], cited
