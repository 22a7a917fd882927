"""Issue 29 point 6: the README runs top to bottom as written, in a fresh copy of the repository.

Every ```python and ```bash block is extracted in order and run in a copy of the checkout's files (``git ls-files``:
what a clone holds, no ``runs/``), each python block as its own ``python -c`` and each bash block as one
``bash -euo pipefail`` script, all in the copy's folder, so a block finds only what an earlier block (or the
clone) made.  Not run, and checked instead: ``pip install -e ".[X]"`` (the extras must exist, and
``[notebook]`` and ``[dev]`` bring JupyterLab) and ``python -m pytest`` (this suite itself).  The one change to
the text: the acquisition server's port 5050 becomes a free port (two runs of this test at once).

Time: the light blocks (no sampler: the events file, the ordering, the exploration, the acquisition loop)
run in the default suite; the whole README top to bottom, the experiments and samplers included
(several minutes on 2 cores), is ``-m slow``.
"""

import os
import re
import shutil
import socket
import subprocess
import sys
import tomllib

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(ROOT, "README.md")
BLOCK = re.compile(r"^```(python|bash)\n(.*?)^```", re.M | re.S)
# a block that samples (JAX), runs a driver or reads what one wrote: the slow test's
HEAVY = ("experiments.", "localize(", "infer_topology", "localize_robot", "localize_rss", "load_run")


def blocks() -> list[tuple[str, str, int]]:
    """(language, code, line of the opening fence) of every python / bash block of the README, in order."""
    with open(README) as f:
        text = f.read()
    return [(m.group(1), m.group(2), text.count("\n", 0, m.start()) + 1) for m in BLOCK.finditer(text)]


def runnable(lang: str, code: str) -> tuple[str, list[str]]:
    """The block without the commands the test does not run (pip install, pytest), and the extras the pip
    install commands name."""
    if lang == "python":
        return code, []
    lines, extras = [], []
    for line in code.splitlines():
        parts = []
        for part in line.split(" && "):
            m = re.match(r'\s*pip install -e "\.\[([\w,]+)\]"\s*$', part)
            if m:
                extras += m.group(1).split(",")
            elif not part.strip().startswith("python -m pytest"):
                parts.append(part)
        lines.append(" && ".join(parts))
    return "\n".join(lines) + "\n", extras


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def clone(tmp_path):
    """The checkout's tracked and untracked-not-ignored files copied into a fresh folder (what a clone holds)."""
    try:
        files = subprocess.run(
            ["git", "ls-files", "-co", "--exclude-standard", "-z"],
            cwd=ROOT,
            capture_output=True,
            check=True,
            timeout=60,
        ).stdout.split(b"\0")
    except (OSError, subprocess.SubprocessError):
        pytest.skip("not a git checkout: no list of a clone's files")
    dst = tmp_path / "clone"
    for name in filter(None, (f.decode() for f in files)):
        src = os.path.join(ROOT, name)
        if os.path.isfile(src):
            os.makedirs(dst / os.path.dirname(name), exist_ok=True)
            shutil.copy2(src, dst / name)
    return dst


def _run(lang, code, line, cwd, timeout):
    env = dict(os.environ, PYTHONPATH=str(cwd), MPLBACKEND="Agg")
    env.pop("SENSORCAL_TOKEN", None)
    if lang == "python":
        cmd = [sys.executable, "-c", code]
    else:
        # a background job the block starts (the server) is stopped when the block ends, however it ends
        cmd = ["bash", "-euo", "pipefail", "-c", "trap 'kill $(jobs -p) 2>/dev/null || true' EXIT\n" + code]
        env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"README.md line {line} ({lang}) failed:\n{code}\n--- stderr:\n{p.stderr[-4000:]}"
    return p


def _run_all(clone, heavy: bool, timeout: float):
    port = str(_free_port())
    ran = []
    for lang, code, line in blocks():
        code, _ = runnable(lang, code)
        if not heavy and any(h in code for h in HEAVY):
            continue
        code = code.replace(":5050", f":{port}").replace("--port 5050", f"--port {port}")
        ran.append((line, _run(lang, code, line, clone, timeout)))
    return ran


def test_every_block_is_python_or_bash_and_parses():
    bs = blocks()
    assert len(bs) >= 10
    with open(README) as f:
        fences = [line for line in f if line.startswith("```")]
    # every fenced block but the diagram (a bare fence) is python or bash, and each is closed
    opened = [f.strip() for f in fences[::2]]
    assert sorted(set(opened)) == ["```", "```bash", "```python"] and opened.count("```") == 1
    for lang, code, line in bs:
        if lang == "python":
            compile(code, f"README.md:{line}", "exec")
        else:
            p = subprocess.run(["bash", "-n", "-c", code], capture_output=True, text=True, timeout=30)
            assert p.returncode == 0, (line, p.stderr)


def test_the_pip_extras_exist_and_bring_jupyterlab():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        extras = tomllib.load(f)["project"]["optional-dependencies"]
    named = [e for lang, code, _ in blocks() for e in runnable(lang, code)[1]]
    assert "dev" in named and set(named) <= set(extras)
    for name in ("dev", "notebook"):
        assert any(re.match(r"jupyterlab\b", d) for d in extras[name]), name
        assert any(re.match(r"ipykernel\b", d) for d in extras[name]), name
    with open(README) as f:
        text = f.read()
    for name in re.findall(r'pip install -e "\.\[(\w+)\]"', text) + re.findall(r'`"\.\[(\w+)\]"`', text):
        assert name in extras, name


def test_every_file_a_block_reads_is_made_by_an_earlier_block_or_in_the_clone():
    """The names the README's blocks read (``events.csv``, ``my_network``, ``runs/...``) appear before, in the
    block that writes them, or are files of the repository (a quick check; the slow test runs them)."""
    reads = re.compile(r'(?:load_run|load_rss_folder|infer_topology|level_two)\("([^"]+)"|client (\S+\.csv)')
    seen = ""
    for _, code, line in blocks():
        for m in reads.finditer(code):
            name, before = m.group(1) or m.group(2), seen + code[: m.start()]
            made = f'"{name}"' in before or (name.startswith("runs/") and f"--out {name}" in before)
            if name == "runs/pslp-default":  # the first command's run folder (the config's name)
                made = "configs/pslp/default.yaml" in before
            assert made or os.path.exists(os.path.join(ROOT, name)), f"README.md line {line} reads {name!r}"
        seen += code


def test_the_light_blocks_run_in_order(clone):
    ran = _run_all(clone, heavy=False, timeout=300)
    assert len(ran) >= 4
    assert (clone / "events.csv").read_text().startswith("time,sensor\n")
    assert (clone / "top.png").stat().st_size > 0
    exported = (clone / "exported.csv").read_text().splitlines()
    assert exported[0] == "time,sensor" and len(exported) == len((clone / "events.csv").read_text().splitlines())


@pytest.mark.slow
def test_the_readme_runs_top_to_bottom(clone):
    ran = _run_all(clone, heavy=True, timeout=1200)
    assert len(ran) == len(blocks())
    assert (clone / "runs" / "pslp-default" / "summary.json").exists()
    assert (clone / "runs" / "my_sweep" / "points.csv").exists()
