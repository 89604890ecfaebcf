"""The article's figures, regenerated from saved runs: ``python -m benchmarks.figures``.

A modular registry: each module listed in :data:`FIGURE_MODULES` defines ``FIGURES``, a tuple of
:class:`FigureSpec` (id, the runs it needs as :class:`RunSpec`, and a ``draw`` function). Adding
figures from another module is one line in :data:`FIGURE_MODULES`.

Runs are simulated once and stored in ``<out>/runs/<name>.npz`` (``SimResult.save``) with a
``<name>.json`` sidecar holding the run's key (scenario id, overrides and fingerprint,
controller name and its full resolved parameters, seed, index). Drawing loads them
(``SimResult.load``); a run is re-simulated only when missing, when its key changed (e.g. new
default gains), or with ``--rerun``. Writes ``<out>/<id>.png`` and ``<out>/README.md`` (captions
with the measured numbers each figure reports) and ``<out>/config.json``.

    python -m benchmarks.figures                 # all figures into results/figures/
    python -m benchmarks.figures --only fig3,fig4 --rerun
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import json
import time
from pathlib import Path

from benchmarks.harness.provenance import collect, finish, git_revision, write_json

from .spec import Drawn, FigureSpec, RunSpec

__all__ = ["FIGURE_MODULES", "RunSpec", "FigureSpec", "Drawn", "registry", "load_runs", "main",
           "build_parser"]

#: Modules whose ``FIGURES`` are collected, in order.
FIGURE_MODULES: tuple[str, ...] = (
    "benchmarks.figures.smc",
    "benchmarks.figures.apf",
)


def registry() -> dict[str, FigureSpec]:
    """All figures of :data:`FIGURE_MODULES`, by id (a module that is absent is skipped)."""
    out: dict[str, FigureSpec] = {}
    for mod_name in FIGURE_MODULES:
        try:
            mod = importlib.import_module(mod_name)
        except ModuleNotFoundError as exc:
            if exc.name == mod_name:
                continue
            raise
        for spec in getattr(mod, "FIGURES", ()):
            if spec.id in out:
                raise ValueError(f"figures: duplicate figure id {spec.id!r} in {mod_name}")
            out[spec.id] = spec
    return out


def _digest(key: dict) -> str:
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=repr).encode()).hexdigest()[:16]


def load_runs(specs, run_dir: Path, *, rerun: bool = False, log=print) -> dict:
    """Load (simulating when missing or stale) the runs, by name -> SimResult."""
    from usvopt.simulate import SimResult, simulate

    run_dir.mkdir(parents=True, exist_ok=True)
    out = {}
    for spec in specs:
        if spec.name in out:
            continue
        npz, side = run_dir / f"{spec.name}.npz", run_dir / f"{spec.name}.json"
        key = spec.key()
        digest = _digest(key)
        fresh = (not rerun and npz.exists() and side.exists()
                 and json.loads(side.read_text()).get("digest") == digest)
        if fresh:
            out[spec.name] = SimResult.load(npz)
            continue
        sc, ctrl = spec.build()
        t0 = time.perf_counter()
        res = simulate(sc, ctrl, seed=spec.seed, index=spec.index)
        log(f"  simulated {spec.name} ({res.status}, {time.perf_counter() - t0:.1f} s)")
        res.save(npz)
        write_json(side, {"digest": digest, "key": key, "status": res.status,
                          "git_revision": git_revision()})
        out[spec.name] = SimResult.load(npz)
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.figures", description=__doc__.split("\n")[0])
    p.add_argument("--only", default="", help="comma-separated figure ids (default: all)")
    p.add_argument("--rerun", action="store_true", help="re-simulate every needed run")
    p.add_argument("--out", default="results/figures")
    p.add_argument("--list", action="store_true", help="list the figure ids and exit")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    reg = registry()
    if args.list:
        for fid, spec in reg.items():
            print(f"{fid}: {spec.title}")
        return 0
    ids = [s.strip() for s in args.only.split(",") if s.strip()] or list(reg)
    bad = [i for i in ids if i not in reg]
    if bad:
        parser.exit(2, f"figures: unknown figure {bad[0]!r}; known: {', '.join(reg)}\n")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    drawn = {}
    for fid in ids:
        spec = reg[fid]
        print(f"{fid}: {spec.title}")
        runs = load_runs(spec.runs, out / "runs", rerun=args.rerun)
        d = spec.draw(runs)
        d.figure.savefig(out / f"{fid}.png", dpi=120)
        drawn[fid] = d

    # README: keep the sections of figures not redrawn this time.
    sections_path = out / "sections.json"
    sections = json.loads(sections_path.read_text()) if sections_path.exists() else {}
    for fid, d in drawn.items():
        sections[fid] = {"title": reg[fid].title, "caption": d.caption, "numbers": d.numbers,
                         "runs": [r.name for r in reg[fid].runs]}
    order = [f for f in reg if f in sections] + [f for f in sections if f not in reg]
    write_json(sections_path, {f: sections[f] for f in order})
    _write_readme(out / "README.md", {f: sections[f] for f in order})
    cfg = {**collect("benchmarks.figures", argv), "figures": ids,
           "modules": list(FIGURE_MODULES), "wall_time_s": time.perf_counter() - t0}
    write_json(out / "config.json", finish(cfg))
    print(f"wrote {len(ids)} figure(s) to {out} in {cfg['wall_time_s']:.0f} s")
    return 0


def _write_readme(path: Path, sections: dict) -> None:
    L = ["# Figures of the article, regenerated",
         "",
         "Made by `python -m benchmarks.figures` from the saved runs in `runs/` (each `.json` "
         "sidecar holds the run's scenario, overrides, fingerprint, controller parameters, seed "
         "and git revision; `config.json` the last command). Numbers below are measured on "
         "those runs by `usvopt.metrics`.",
         ""]
    for fid, s in sections.items():
        L += [f"## {fid}: {s['title']}", "", f"![{fid}]({fid}.png)", "", s["caption"], ""]
    path.write_text("\n".join(L) + "\n")

