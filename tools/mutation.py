"""Mutation testing of the kernels, the loop's bookkeeping, the sweep keys and the 3D scene.

Each mutant is one small edit of one source file (an operator swapped, a comparison turned,
``and`` for ``or``, a sign dropped, a constant changed, an index shifted); the tool applies
the mutants one at a time in a scratch copy of the checkout, runs the fast test files chosen
for that module and counts the mutant killed when they fail (or time out).

Why a script of its own and not mutmut or cosmic-ray: most of these modules are numba
kernels. mutmut 3 rewrites every function into a Python trampoline that numba cannot
compile, and both tools run each mutant against the project's own numba cache, which keys a
function by its own file's stamp only (``bws_mj.numba_cache.numba_cache_dir``): a mutant of
rope_sections.py would run with the old ``_capstan`` compiled into kernels' cache. Here every
mutant gets its own cache, seeded from the unmutated run's (hard links: numba replaces files,
it never writes into them), with the entries of the mutated module and of every module that
imports it removed, so only those recompile.

    python tools/mutation.py                      # every module (make mutation)
    python tools/mutation.py --module kernel      # the modules whose path contains "kernel"
    python tools/mutation.py --list               # the mutants, without running them
    python tools/mutation.py --max 40 --seed 1    # at most 40 mutants a module (a sample)

It prints one line per mutant and a score per module (killed / total), and writes them as
JSON to ``--out`` (default out/mutation/results.json).
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Module -> the fast test files that should catch its mutants.
TARGETS: dict[str, tuple[str, ...]] = {
    "controllers/kernel.py": ("tests/test_oracle_controllers.py", "tests/test_controllers.py"),
    "controllers/kernel_force_integral.py": ("tests/test_oracle_controllers.py",),
    "bws_mj/plants/lumped.py": ("tests/test_oracle_plants.py", "tests/test_lumped.py"),
    "bws_mj/plants/mujoco/kernels.py": ("tests/test_oracle_plants.py",),
    "bws_mj/plants/mujoco/rope_sections.py": ("tests/test_oracle_plants.py",),
    "bws_mj/loop/period.py": ("tests/test_oracle_loop.py",),
    "bws_mj/sweep/spec.py": ("tests/test_oracle_sweep.py",),
    "bws_mj/mcap/scene3d.py": ("tests/test_oracle_scene.py", "tests/test_scene_instants.py",
                               "tests/test_camera_calibration.py"),
    "bws_mj/params/fields.py": ("tests/test_oracle_params.py", "tests/test_params.py"),
}
#: Where a module is large, the functions mutated (the rest of the module is not the subject).
FUNCTIONS: dict[str, tuple[str, ...]] = {
    "bws_mj/sweep/spec.py": ("_make_point", "derived_seed", "canonical_hash"),
}

#: Mutants that cannot change what the code computes (checked by reading them), by label:
#: left out of the score, listed with it.
EQUIVALENT: dict[str, str] = {
    "bws_mj/plants/mujoco/kernels.py:152 constant: '1.0' -> '2.0'":
        "S_HAVEPREV is a flag, only compared with 0",
    "bws_mj/plants/lumped.py:45 constant: '4' -> '5'":
        "A[2:4, 2:5] of a 4 x 4 array is A[2:4, 2:4]",
    "bws_mj/sweep/spec.py:328 constant: '1' -> '2'":
        "SeedSequence.generate_state(2)[0] is generate_state(1)[0] (the first word of one "
        "stream); the line's other 1 (>> 1) is killed",
    "bws_mj/sweep/spec.py:340 constant: '1' -> '2'":
        "a parameter's name is section.field: one dot, split once or twice alike",
    "bws_mj/mcap/scene3d.py:329 index: 'np.ndarray' -> '(np.ndarray) + 1'":
        "an annotation (never evaluated: from __future__ import annotations)",
    "bws_mj/mcap/scene3d.py:339 constant: '0' -> '1'":
        "the points of an instant not shown: never written",
    "bws_mj/plants/lumped.py:257 constant: '0.0' -> '1.0'":
        "extras() returns the extras, which do not read the torso's velocity",
}

#: Compiled packages: the mutated module's cache entries and its importers' are dropped.
COMPILED = ("bws_mj", "controllers", "analysis")

BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//",
          ast.Mod: "%", ast.Pow: "**"}
BIN_SWAP = {"+": "-", "-": "+", "*": "/", "/": "*", "//": "*", "%": "//", "**": "*"}
CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
#: Comparisons turned into their negation (a boundary shift, < for <=, is mostly equivalent on
#: floats).
CMP_SWAP = {"<": ">=", "<=": ">", ">": "<=", ">=": "<", "==": "!=", "!=": "=="}


@dataclass
class Mutant:
    """One edit: replace source[start:end] (character offsets) by ``new``."""

    module: str
    line: int
    kind: str
    start: int
    end: int
    old: str
    new: str
    status: str = ""
    seconds: float = 0.0

    def label(self) -> str:
        return f"{self.module}:{self.line} {self.kind}: {self.old!r} -> {self.new!r}"


def _offsets(src: str) -> list[int]:
    starts = [0]
    for line in src.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))
    return starts


def _skipped_lines(tree: ast.AST) -> set[int]:
    """Lines not worth mutating: docstrings, f-strings' text, raise statements (messages),
    ``__all__``, the ``# pragma: no mutate`` ones are handled by the caller."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Raise | ast.Assert):
            skip.update(range(node.lineno, (node.end_lineno or node.lineno) + 1))
        if isinstance(node, ast.FunctionDef | ast.ClassDef | ast.Module) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) \
                    and isinstance(first.value.value, str):
                skip.update(range(first.lineno, (first.end_lineno or first.lineno) + 1))
    return skip


def mutants_of(module: str) -> list[Mutant]:
    """Returns every mutant of ``module`` (a path relative to the checkout)."""
    src = (ROOT / module).read_text()
    tree = ast.parse(src)
    off = _offsets(src)
    lines = src.splitlines()
    skip = _skipped_lines(tree)
    # Code only: the functions' bodies (module-level tables such as the slots' layout are
    # data, consistent wherever they are read).
    inside: set[int] = set()
    only = FUNCTIONS.get(module)
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and (only is None or node.name in only):
            inside.update(range(node.body[0].lineno, (node.end_lineno or node.lineno) + 1))

    def pos(lineno: int, col: int) -> int:
        # ast columns are UTF-8 byte offsets; these sources are ASCII where code is.
        return off[lineno - 1] + col

    out: list[Mutant] = []

    def add(node: ast.AST, kind: str, start: int, end: int, new: str) -> None:
        line = src.count("\n", 0, start) + 1
        if line in skip or line not in inside or "no mutate" in lines[line - 1]:
            return
        old = src[start:end]
        if old != new:
            out.append(Mutant(module, line, kind, start, end, old, new))

    def gap_op(a: ast.AST, b: ast.AST, symbol: str) -> tuple[int, int] | None:
        """Returns the offsets of ``symbol`` between the end of a and the start of b."""
        s = pos(a.end_lineno, a.end_col_offset)  # type: ignore[attr-defined]
        e = pos(b.lineno, b.col_offset)  # type: ignore[attr-defined]
        text = src[s:e]
        code = re.sub(r"#[^\n]*", lambda m: " " * len(m.group()), text)
        pattern = re.escape(symbol) if symbol[0] in "+-*/%<>=!" else rf"\b{symbol}\b"
        found = [m for m in re.finditer(pattern, code)
                 if not (symbol in ("*", "/") and code[m.end():m.end() + 1] == symbol)
                 and not (symbol in ("*", "/") and m.start() > 0 and code[m.start() - 1] == symbol)
                 and not (symbol in ("<", ">") and code[m.end():m.end() + 1] == "=")]
        if len(found) != 1:
            return None
        return s + found[0].start(), s + found[0].end()

    for node in ast.walk(tree):
        if isinstance(node, ast.BinOp) and type(node.op) in BINOPS:
            sym = BINOPS[type(node.op)]
            span = gap_op(node.left, node.right, sym)
            if span:
                add(node, "binop", *span, BIN_SWAP[sym])
        elif isinstance(node, ast.AugAssign) and type(node.op) in BINOPS:
            sym = BINOPS[type(node.op)] + "="
            span = gap_op(node.target, node.value, sym)
            if span:
                add(node, "augassign", *span, BIN_SWAP[sym[:-1]] + "=")
        elif isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in CMPOPS:
            sym = CMPOPS[type(node.ops[0])]
            span = gap_op(node.left, node.comparators[0], sym)
            if span:
                add(node, "compare", *span, CMP_SWAP[sym])
        elif isinstance(node, ast.BoolOp):
            sym = "and" if isinstance(node.op, ast.And) else "or"
            span = gap_op(node.values[0], node.values[1], sym)
            if span:
                add(node, "boolop", *span, "or" if sym == "and" else "and")
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            s = pos(node.lineno, node.col_offset)
            if src[s] == "-":
                add(node, "sign", s, s + 1, "")
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            s = pos(node.lineno, node.col_offset)
            if src[s:s + 4] == "not ":
                add(node, "not", s, s + 4, "")
        elif isinstance(node, ast.Constant) and type(node.value) in (int, float) \
                and not isinstance(node.value, bool):
            s = pos(node.lineno, node.col_offset)
            e = pos(node.end_lineno, node.end_col_offset)  # type: ignore[arg-type]
            v = node.value
            new = repr(v + 1) if isinstance(v, int) else ("1.0" if v == 0 else repr(v * 2))
            add(node, "constant", s, e, new)
        elif isinstance(node, ast.Subscript) and not isinstance(node.slice, ast.Slice | ast.Tuple):
            sl = node.slice
            s = pos(sl.lineno, sl.col_offset)
            e = pos(sl.end_lineno, sl.end_col_offset)  # type: ignore[arg-type]
            if isinstance(sl, ast.Constant) and isinstance(sl.value, str):
                continue
            if isinstance(sl, ast.Constant) and isinstance(sl.value, int):
                continue  # the constant mutation shifts it already
            add(node, "index", s, e, f"({src[s:e]}) + 1")
    out.sort(key=lambda m: (m.start, m.kind))
    # One mutant an edit (a constant inside an index is mutated once, as a constant).
    seen: set[tuple[int, int, str]] = set()
    unique = []
    for m in out:
        key = (m.start, m.end, m.new)
        if key not in seen:
            seen.add(key)
            unique.append(m)
    return unique


def _importers(module: str) -> set[str]:
    """Returns the stems of the compiled modules that import ``module`` (transitively)."""
    dotted = module[:-3].replace("/", ".")
    if dotted == "bws_mj.mjcf":
        return set()
    files = [p for top in COMPILED for p in (ROOT / top).rglob("*.py")]
    texts = {p: p.read_text() for p in files}
    names = {dotted}
    stems = {Path(module).stem}
    changed = True
    while changed:
        changed = False
        for p, t in texts.items():
            d = str(p.relative_to(ROOT))[:-3].replace("/", ".")
            if d in names:
                continue
            if any(re.search(rf"\b{re.escape(n)}\b|from {re.escape(n.rsplit('.', 1)[0])} import "
                             rf"[^\n]*\b{re.escape(n.rsplit('.', 1)[1])}\b", t) for n in names):
                names.add(d)
                stems.add(p.stem)
                changed = True
    return stems


def _seed_cache(base: Path, dest: Path, stems: set[str]) -> None:
    """Copies the cache ``base`` into ``dest`` as hard links, less the entries of ``stems``."""
    for path in base.rglob("*"):
        if path.is_dir():
            continue
        stem = path.name.split(".", 1)[0]
        if stem in stems:
            continue
        target = dest / path.relative_to(base)
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(path, target)
        except OSError:
            shutil.copy2(path, target)


def _run_tests(work: Path, tests: tuple[str, ...], cache: Path, timeout: float) -> tuple[str, str]:
    # NUMBA_BOUNDSCHECK: an index a mutant shifts out of its array raises instead of reading
    # (or writing) whatever memory is there.
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONDONTWRITEBYTECODE": "1",
           "NUMBA_BOUNDSCHECK": "1",
           "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-p",
           "no:randomly", *tests]
    try:
        run = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True,
                             timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return "timeout", ""
    return ("passed" if run.returncode == 0 else "failed"), run.stdout[-3000:] + run.stderr[-2000:]


def _scratch_checkout(dest: Path) -> None:
    """Copies the checkout's sources (what the tests import and read) into ``dest``."""
    keep = ("bws_mj", "controllers", "analysis", "mjcf", "foxglove", "tests", "docs",
            "examples", "studies", "benchmarks", "tools")
    for name in keep:
        if (ROOT / name).exists():
            shutil.copytree(ROOT / name, dest / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for name in ("pyproject.toml", "README.md", "Makefile"):
        if (ROOT / name).exists():
            shutil.copy2(ROOT / name, dest / name)
    (dest / ".git").mkdir()  # a checkout to bws_mj.numba_cache.numba_cache_dir (NUMBA_CACHE_DIR wins anyway)


def run_module(module: str, mutants: list[Mutant], work: Path, timeout: float) -> None:
    if not mutants:
        return
    tests = TARGETS[module]
    base = work.parent / f"cache-base-{Path(module).stem}"
    shutil.rmtree(base, ignore_errors=True)
    t0 = time.perf_counter()
    status, log = _run_tests(work, tests, base, timeout * 4)
    if status != "passed":
        raise SystemExit(f"the unmutated tests of {module} do not pass ({status}):\n{log}")
    base_s = time.perf_counter() - t0
    print(f"== {module}: {len(mutants)} mutants, tests {' '.join(tests)} "
          f"(unmutated: {base_s:.1f} s)", flush=True)
    stems = _importers(module) if module.split("/")[0] in COMPILED else set()
    path = work / module
    original = path.read_text()
    for i, m in enumerate(mutants):
        cache = work.parent / f"cache-{i}"
        _seed_cache(base, cache, stems)
        path.write_text(original[:m.start] + m.new + original[m.end:])
        t0 = time.perf_counter()
        try:
            status, _ = _run_tests(work, tests, cache, max(timeout, 3 * base_s))
        finally:
            path.write_text(original)
            shutil.rmtree(cache, ignore_errors=True)
        m.seconds = time.perf_counter() - t0
        m.status = "survived" if status == "passed" else ("timeout" if status == "timeout"
                                                           else "killed")
        print(f"  [{i + 1}/{len(mutants)}] {m.status:8s} {m.seconds:5.1f} s  {m.label()}",
              flush=True)
    shutil.rmtree(base, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--module", action="append", default=[],
                    help="run the modules whose path contains this text (repeatable)")
    ap.add_argument("--max", type=int, default=0, help="at most this many mutants a module "
                    "(a random sample, fixed by --seed; 0: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds a mutant's tests "
                    "may run at least (3x the unmutated run's if longer)")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--out", default="out/mutation/results.json")
    ap.add_argument("--rerun", metavar="RESULTS", help="run again the survivors of an earlier "
                    "--out file (the same sources), keeping the others' results")
    args = ap.parse_args(argv)
    modules = [m for m in TARGETS if not args.module or any(s in m for s in args.module)]
    if not modules:
        ap.error(f"--module matches none of {', '.join(TARGETS)}")
    plan: dict[str, list[Mutant]] = {}
    todo: dict[str, list[Mutant]] = {}
    if args.rerun:
        earlier = json.loads(Path(args.rerun).read_text())
        for module in modules:
            if module in earlier:
                plan[module] = [Mutant(**m) for m in earlier[module]["mutants"]]
                todo[module] = [m for m in plan[module] if m.status == "survived"]
    else:
        for module in modules:
            ms = mutants_of(module)
            if args.max and len(ms) > args.max:
                ms = sorted(random.Random(f"{args.seed}:{module}").sample(ms, args.max),
                            key=lambda m: m.start)
            plan[module] = todo[module] = ms
    if args.list:
        for module, ms in plan.items():
            print(f"== {module}: {len(ms)} mutants")
            for m in ms:
                print("  " + m.label())
        return 0
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="bws-mutation-") as tmp:
        work = Path(tmp) / "checkout"
        _scratch_checkout(work)
        for module, ms in plan.items():
            run_module(module, todo[module], work, args.timeout)
            killed = sum(m.status in ("killed", "timeout") for m in ms)
            equivalent = [m.label() for m in ms if m.status == "survived"
                          and m.label() in EQUIVALENT]
            results[module] = {"killed": killed, "total": len(ms),
                               "equivalent": equivalent,
                               "survivors": [m.label() for m in ms if m.status == "survived"
                                             and m.label() not in EQUIVALENT],
                               "mutants": [asdict(m) for m in ms]}
    print("\nmodule                                  killed / total  (less equivalent)")
    for module, r in results.items():
        n = r["total"] - len(r["equivalent"])
        pct = 100.0 * r["killed"] / n if n else float("nan")
        print(f"{module:40s} {r['killed']:4d} / {r['total']:<4d} {r['killed']:4d} / {n:<4d} "
              f"({pct:.0f} %)")
    for module, r in results.items():
        for s in r["survivors"]:
            print("survived: " + s)
        for s in r["equivalent"]:
            print(f"equivalent: {s} ({EQUIVALENT[s]})")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
