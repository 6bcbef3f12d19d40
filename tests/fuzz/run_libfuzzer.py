"""Build and run the libFuzzer harness (tests/fuzz/libfuzzer.c) on the generated controllers.

``python tests/fuzz/run_libfuzzer.py --steps 10000000`` builds the harness with clang
(``-fsanitize=fuzzer,address,undefined``), writes a seed corpus, and runs libFuzzer in rounds until the
harness has made that many controller steps in total (both controllers; the harness counts them and
prints ``fuzz-steps:`` at exit). Corpus, crash inputs and logs go under ``build/fuzz/``. It prints the
totals (steps per controller, executions, libFuzzer's cov/ft, time) and exits 1 on any finding.

Only the standard library: the fuzz run does not depend on the Python design package.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = ROOT / "tests" / "fuzz"
GENERATED = ROOT / "generated"
OUT = ROOT / "build" / "fuzz"
CC = "clang"
HARNESS = (HERE / "libfuzzer.c", HERE / "libfuzzer_ctl.inc")
LIB_SOURCES = ("pt3sm.c", "ism3.c")
LIB_DEPS = ("pt3sm.h", "pt3sm_kernel.inc", "ism3.h", "ism3_kernel.inc")
WARN = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror")
OPT = ("-O1", "-g", "-fno-omit-frame-pointer", "-fno-sanitize-recover=all")
SAN_OBJ = "-fsanitize=fuzzer-no-link,address,undefined"  # coverage in the library too
SAN_LINK = "-fsanitize=fuzzer,address,undefined"
INSTALL_HINT = "apt-get install clang libclang-rt-14-dev"
ARTIFACT = re.compile(r"Test unit written to (\S*(?:crash|leak|timeout|oom)-[0-9a-f]+)")
STEPS = re.compile(r"^fuzz-steps: pt3sm=(\d+) ism3=(\d+)$", re.M)
COUNTS = re.compile(r"^fuzz-counts (\w+): (.*)$", re.M)
COV = re.compile(r"^#(\d+)\s+\w+\s+cov: (\d+) ft: (\d+)", re.M)
DONE = re.compile(r"^Done (\d+) runs in (\d+) second", re.M)
VIOLATION = re.compile(r"^CONTRACT VIOLATION (\w+) rule=([\w-]+): (.*)$", re.M)
SANITIZER = re.compile(r"^SUMMARY: (\w+): (.*)$", re.M)


class BuildError(RuntimeError):
    """The harness did not compile or link."""


def toolchain_problem(cc: str = CC) -> str | None:
    """None when ``cc`` links a libFuzzer + ASan + UBSan binary, else why not (with "not installed")."""
    if shutil.which(cc) is None:
        return f"{cc} not installed ({INSTALL_HINT})"
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "probe.c"
        src.write_text("#include <stddef.h>\n#include <stdint.h>\n"
                       "int LLVMFuzzerTestOneInput(const uint8_t *d, size_t n);\n"
                       "int LLVMFuzzerTestOneInput(const uint8_t *d, size_t n) { (void)d; (void)n; return 0; }\n")
        proc = subprocess.run([cc, SAN_LINK, str(src), "-o", str(Path(tmp) / "probe")], capture_output=True,
                              text=True, timeout=120)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return f"{cc}'s libFuzzer/sanitizer runtime not installed ({INSTALL_HINT}): {last}"
    return None


def _digest(paths: Sequence[Path], flags: Sequence[str]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    h.update("\0".join(flags).encode())
    return h.hexdigest()[:16]


def _run_cc(cmd: Sequence[str]) -> None:
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=900)
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(map(str, cmd))}\n{proc.stderr[-4000:]}")


def build(*, lib: Path = GENERATED, state_finite: bool = True, selftest: bool = False, out: Path = OUT,
          cc: str = CC) -> Path:
    """The harness binary for the controllers in ``lib`` (default generated/); rebuilt only on a change.

    The library objects (the slow part) are cached by the digest of their sources; the harness is linked
    per variant (``-DCHECK_STATE_FINITE``, ``-DFUZZ_SELFTEST``).
    """
    lib = lib.resolve()
    lib_files = [lib / n for n in (*LIB_SOURCES, *LIB_DEPS)]
    obj_flags = [*WARN, *OPT, SAN_OBJ, f"-I{lib}"]
    obj_dir = out / "obj" / _digest(lib_files, [cc, *obj_flags])
    objs = [obj_dir / (Path(n).stem + ".o") for n in LIB_SOURCES]
    if not all(o.exists() for o in objs):
        obj_dir.mkdir(parents=True, exist_ok=True)
        for src, obj in zip(LIB_SOURCES, objs, strict=True):
            tmp = obj.with_suffix(".o.tmp")
            _run_cc([cc, *obj_flags, "-c", lib / src, "-o", tmp])
            tmp.replace(obj)  # by rename: a concurrent reader never sees half an object
    defines = [f"-DCHECK_STATE_FINITE={int(state_finite)}", f"-DFUZZ_SELFTEST={int(selftest)}"]
    link_flags = [*WARN, *OPT, SAN_LINK, f"-I{lib}", *defines]
    key = _digest([*HARNESS, *lib_files], [cc, *link_flags])
    name = "libfuzzer" + ("_selftest" if selftest else "") + ("" if state_finite else "_nostate")
    exe = out / "bin" / f"{name}-{key}"
    if not exe.exists():
        exe.parent.mkdir(parents=True, exist_ok=True)
        tmp = exe.with_suffix(".tmp")
        _run_cc([cc, *link_flags, HARNESS[0], *objs, "-lm", "-o", tmp])
        tmp.replace(exe)
    return exe


# --- the seed corpus: the harness's byte format, written from Python --------------------------------

OP_BURST, OP_LONG_BURST, OP_STEP, OP_NULL_STEP, OP_SET, OP_INIT, OP_UNINIT, OP_SET_DEFAULT = 0, 6, 8, 10, 11, 13, 14, 15
MUT_SCALE, MUT_SPECIAL = 0x00, 0x80  # mutate(): c >> 5 == 0 scales by 2^((b - 128) / 8); == 4 a special value
SPECIAL_NAN, SPECIAL_INF = 0, 1


def init_op(*, overwrites: Sequence[tuple[int, bytes]] = (), nulls: int = 0, meas: bytes | None = None) -> bytes:
    """init's bytes (without an op code: the program's first call). ``overwrites``: (field index, mutation)."""
    assert len(overwrites) <= 3 and nulls in (0, 4, 5, 6, 7)
    f = nulls | (len(overwrites) << 3) | (0x80 if meas is not None else 0)
    return bytes([f]) + b"".join(bytes([i]) + m for i, m in overwrites) + (meas or b"")


def scaled(factor: float) -> bytes:
    """A mutation that multiplies a field by ~factor (2^(k/8) steps)."""
    return bytes([MUT_SCALE, max(0, min(255, 128 + round(8 * math.log2(factor))))])


def burst(n: int, *, long: bool = False, glitch: int = 0, amp: float = 0.04, omega: float = 1.0,
          err: float = 1e-4, dp: float = 2e3, p0: float = 4.2e5, seed: int = 0x0102) -> bytes:
    """n steps (x16 when long) along the nominal trajectory; glitch/1024 of them with one bad field."""
    def lg(v: float, base: float, per: int) -> int:
        return max(0, min(255, round(per * math.log2(v / base))))

    return bytes([OP_LONG_BURST if long else OP_BURST, n - 1, glitch, round(255 * amp / 0.072), lg(omega, 0.1, 32),
                  lg(err, 1e-6, 16), lg(dp, 10.0, 16), round(255 * (p0 - 1.5e5) / 5e5), seed >> 8, seed & 255])


def param_index(header: Path, prefix: str, name: str, element: int = 0) -> int:
    """Index of ``name[element]`` in ``<prefix>_params`` read as doubles, from the header's struct."""
    text = header.read_text()
    end = text.index(f"}} {prefix}_params;")
    body = text[text.rindex("typedef struct {", 0, end):end]
    i = 0
    for m in re.finditer(prefix + r"_real (\w+)(?:\[(\d+)\])?;", body):
        if m.group(1) == name:
            return i + element
        i += int(m.group(2) or 1)
    raise KeyError(f"{prefix}_params.{name}")


def program(ism: bool, init: bytes, *ops: bytes) -> bytes:
    return bytes([int(ism)]) + init + b"".join(ops)


def seeds() -> dict[str, bytes]:
    """A few programs per controller that reach the law's normal path, the recovery and every op."""
    nan_y = bytes([OP_STEP, 1 << 3, 0, MUT_SPECIAL | SPECIAL_NAN])  # one step with y = NaN
    out: dict[str, bytes] = {}
    for ism, name in ((False, "pt3sm"), (True, "ism3")):
        out[f"{name}-nominal"] = program(ism, init_op(), burst(256, long=True))
        out[f"{name}-mixed"] = program(
            ism, init_op(overwrites=[(0, scaled(1.2))]),
            burst(200), bytes([OP_SET, 0x00, 1]) + scaled(0.9), burst(100, glitch=64), nan_y, burst(50),
            bytes([OP_NULL_STEP, 0]), bytes([OP_NULL_STEP, 1]), burst(20, amp=0.07, omega=20.0),
            bytes([OP_SET_DEFAULT, 0]), bytes([OP_INIT]) + init_op(nulls=5), burst(3),
            bytes([OP_INIT]) + init_op(), bytes([OP_UNINIT, 0xa5]), burst(2), bytes([OP_INIT]) + init_op(),
            burst(255, long=True, err=3e-3, dp=5e4))
        out[f"{name}-bad-first"] = program(
            ism, init_op(meas=bytes([MUT_SPECIAL | SPECIAL_INF]) + bytes([0xe0] * 8)), burst(200))
    return out


def write_seeds(directory: Path) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    for name, data in seeds().items():
        (directory / name).write_bytes(data)
    return directory


# --- running and reading libFuzzer ----------------------------------------------------------------


@dataclass
class Result:
    """What one libFuzzer process reported."""

    returncode: int
    seconds: float
    steps: dict[str, int] = field(default_factory=dict)  # per controller, from the harness's counter
    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    runs: int = 0
    cov: int | None = None
    ft: int | None = None
    artifacts: list[Path] = field(default_factory=list)
    violation: tuple[str, str, str] | None = None  # controller, rule, detail
    sanitizer: str | None = None
    log: str = ""

    @property
    def findings(self) -> int:
        """Crash, leak, timeout or OOM inputs written, or a failing exit without one."""
        return max(len(self.artifacts), int(self.returncode != 0))

    @property
    def total_steps(self) -> int:
        return sum(self.steps.values())


def parse(text: str, returncode: int, seconds: float) -> Result:
    res = Result(returncode=returncode, seconds=seconds, log=text)
    if m := list(STEPS.finditer(text)):
        res.steps = {"pt3sm": int(m[-1].group(1)), "ism3": int(m[-1].group(2))}
    for m in COUNTS.finditer(text):
        res.counts[m.group(1)] = {k: int(v) for k, v in (kv.split("=") for kv in m.group(2).split())}
    if m := list(COV.finditer(text)):
        res.cov, res.ft = int(m[-1].group(2)), int(m[-1].group(3))
    if m := DONE.search(text):
        res.runs = int(m.group(1))
    elif m := list(COV.finditer(text)):
        res.runs = int(m[-1].group(1))
    res.artifacts = [Path(p) for p in ARTIFACT.findall(text)]
    if m := VIOLATION.search(text):
        res.violation = (m.group(1), m.group(2), m.group(3))
    if m := SANITIZER.search(text):
        res.sanitizer = f"{m.group(1)}: {m.group(2)}"
    return res


def run(exe: Path, corpus: Path, artifacts: Path, *, runs: int | None = None, max_total_time: int | None = None,
        seed: int = 1, seed_dir: Path | None = None, max_len: int = 2048, log: Path | None = None,
        extra: Sequence[str] = ()) -> Result:
    """One libFuzzer process: new inputs into ``corpus``, crash inputs into ``artifacts``."""
    corpus.mkdir(parents=True, exist_ok=True)
    artifacts.mkdir(parents=True, exist_ok=True)
    cmd = [str(exe), f"-seed={seed}", f"-max_len={max_len}", "-timeout=30", "-print_final_stats=1",
           f"-artifact_prefix={artifacts}/", *extra]
    if runs is not None:
        cmd.append(f"-runs={runs}")
    if max_total_time is not None:
        cmd.append(f"-max_total_time={max_total_time}")
    cmd.append(str(corpus))
    if seed_dir is not None:
        cmd.append(str(seed_dir))
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, errors="replace")
    seconds = time.monotonic() - t0
    text = proc.stdout + proc.stderr
    if log is not None:
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text(text)
    return parse(text, proc.returncode, seconds)


def replay(exe: Path, inputs: Sequence[Path]) -> Result:
    """Runs the given inputs once each (libFuzzer's file mode): a saved crash, a regression input."""
    t0 = time.monotonic()
    proc = subprocess.run([str(exe), *map(str, inputs)], capture_output=True, text=True, errors="replace")
    return parse(proc.stdout + proc.stderr, proc.returncode, time.monotonic() - t0)


@dataclass
class Campaign:
    """Rounds of libFuzzer until the step target: their sums."""

    rounds: list[Result]

    @property
    def steps(self) -> dict[str, int]:
        return {c: sum(r.steps.get(c, 0) for r in self.rounds) for c in ("pt3sm", "ism3")}

    @property
    def runs(self) -> int:
        return sum(r.runs for r in self.rounds)

    @property
    def seconds(self) -> float:
        return sum(r.seconds for r in self.rounds)

    @property
    def findings(self) -> int:
        return sum(r.findings for r in self.rounds)


def campaign(exe: Path, target_steps: int, *, out: Path = OUT, seed: int = 1, first_runs: int = 20000,
             max_rounds: int = 20) -> Campaign:
    """libFuzzer in rounds (each resumes from the corpus) until ``target_steps`` steps or a finding."""
    seed_dir = write_seeds(out / "seeds")
    rounds: list[Result] = []
    runs = first_runs
    while len(rounds) < max_rounds:
        k = len(rounds)
        res = run(exe, out / "corpus", out / "crashes", runs=runs, seed=seed + k, seed_dir=seed_dir,
                  log=out / "logs" / f"round{k}.log")
        rounds.append(res)
        print(f"round {k}: {res.runs} runs, {res.total_steps} steps, cov {res.cov} ft {res.ft}, "
              f"{res.seconds:.1f} s, findings {res.findings}", flush=True)
        done = sum(r.total_steps for r in rounds)
        if res.findings or done >= target_steps or res.total_steps == 0:
            break
        per_run = res.total_steps / max(res.runs, 1)
        runs = max(1000, math.ceil(1.05 * (target_steps - done) / per_run))
    return Campaign(rounds)


def report(c: Campaign) -> str:
    last = c.rounds[-1]
    lines = [f"libFuzzer: {c.runs} executions in {len(c.rounds)} round(s), {c.seconds:.1f} s",
             f"steps: pt3sm {c.steps['pt3sm']}, ism3 {c.steps['ism3']}, total {sum(c.steps.values())}",
             f"coverage (last round): cov {last.cov} ft {last.ft}",
             f"findings: {c.findings}"]
    for r in c.rounds:
        for ctl, k in r.counts.items():
            lines.append(f"  {ctl}: " + " ".join(f"{n}={v}" for n, v in k.items()))
        if r.findings:
            if r.violation:
                lines.append(f"  violation: {r.violation[0]} rule={r.violation[1]}: {r.violation[2]}")
            if r.sanitizer:
                lines.append(f"  sanitizer: {r.sanitizer}")
            lines += [f"  input: {a}" for a in r.artifacts]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=float, default=1e7, help="controller steps in total (both controllers)")
    ap.add_argument("--state-finite", type=int, choices=(0, 1), default=1,
                    help="the rule 'no FAULT bit => finite state' (-DCHECK_STATE_FINITE)")
    ap.add_argument("--lib", type=Path, default=GENERATED, help="folder of the controllers' C (default generated/)")
    ap.add_argument("--out", type=Path, default=OUT, help="corpus, crashes, logs, binaries")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    if problem := toolchain_problem():
        print(f"run_libfuzzer: {problem}", file=sys.stderr)
        return 2
    exe = build(lib=args.lib, state_finite=bool(args.state_finite), out=args.out)
    print(f"harness: {exe.relative_to(ROOT) if exe.is_relative_to(ROOT) else exe}"
          f" (CHECK_STATE_FINITE={args.state_finite}, library {args.lib})", flush=True)
    c = campaign(exe, int(args.steps), out=args.out, seed=args.seed)
    print(report(c))
    if c.findings:
        return 1
    if sum(c.steps.values()) < args.steps:
        print(f"run_libfuzzer: only {sum(c.steps.values())} of {int(args.steps)} steps", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
