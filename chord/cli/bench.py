"""``chord bench``: one of the paper's tables (A-F) with one command: train, evaluate, table.md, chart."""

from __future__ import annotations

from pathlib import Path

from chord.cli.registry import CLIError, Settings, command, resolve_config

BENCH = (
    "Reproduce a table of the CHORD paper: train (or reuse) what each row needs with the same budget for every row "
    "(G_N once per G_N config, shared by the rows whose G_S reads its maps; each row's G_S), reconstruct the test "
    "split with ground-truth poses (+GT.pose; Table A also with the shipped preceding network's, +Est.pose, and its "
    "MPJPE) and score it as `chord eval chord` does, then write OUT/<table>/results.csv, OUT/<table>/table.md (ours "
    "in mm² and in the paper's 10 mm² beside the paper's figures and the undeformed prior's; preset, data, date and "
    "hardware in its header), OUT/<table>/chart.png and OUT/rows/<table>-<row>.json (metrics overall and per "
    "category, seconds, seeds, hardware, config). Runs are keyed by the resolved config, the dataset's checksums and "
    "the prior files: tables sharing OUT share runs, rerunning reuses finished rows, and a killed run picks up at the "
    "row and stage it was on. Tables chord cannot run yet exit with status 2 and say what they need."
)


def _arguments(p) -> None:
    p.add_argument("--table", required=True, type=str.upper, metavar="T[,T...]",
                   help="the paper's table, or several comma-separated, run in order in one process (their rows "
                   "share prepared training samples): A (vs AlignSDF_C/iHOI_C), B (the three awarenesses), "
                   "C (priors), D (pose features), E (appearance features), F (per category)")
    p.add_argument("--data", type=Path, required=True, help="chord dataset folder (train, val and test splits)")
    p.add_argument("--out", type=Path, required=True,
                   help="output folder (created; reuse it to resume or to share runs between tables)")
    p.add_argument("--priors", type=Path, default=None,
                   help="folder of the category priors <category>_<method>.prior (chord prior build); Table C "
                   "needs the voxel, deepsdf and dit files")
    p.add_argument("--rows", default=None, metavar="NAME,NAME",
                   help="run only these rows of the table (comma-separated names as in table.md, e.g. I,I+A+S+P)")
    p.add_argument("--dataset", choices=("comic", "oakink", "dexycb"), default="comic",
                   help="where Table F evaluates the model trained on --data: comic (--data's own test split, the "
                   "default), or the test split of a local OakInk-Image or DexYCB (s0) copy at --root; the prior's "
                   "pose there is fitted to each object model, the hand to the true keypoints. Writes OUT/F-<dataset>/")
    p.add_argument("--root", type=Path, default=None, help="the public dataset's folder (with --dataset oakink|dexycb)")
    p.add_argument("--seed", type=int, default=None,
                   help="train each row's G_S with this seed instead of the preset's (G_N is kept and shared), to "
                   "measure the spread of rows; writes OUT/<table>-seed<S>/ and OUT/rows/<table>-seed<S>-<row>.json")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (log lines only)")


def _presets():
    from chord.bench.harness import PRESETS

    return PRESETS


def _tables(args):
    """The tables ``--table`` names (each checked runnable), the ``--rows`` and the test set."""
    from chord.bench.harness import EvalData
    from chord.bench.tables import get_table

    names = [t.strip() for t in args.table.split(",") if t.strip()]
    if not names:
        raise CLIError("--table: name at least one table (A-F)")
    try:
        tables = [get_table(n) for n in names]
    except ValueError as e:
        raise CLIError(f"--table: {e}") from None
    for table in tables:
        table.check_available()  # before any work: one line, exit 2
    rows = [r.strip() for r in args.rows.split(",") if r.strip()] if args.rows else None
    if rows and len(tables) > 1:
        raise CLIError("--rows selects rows of one table; name one table with --table")
    if args.dataset == "comic":
        return tables, rows, EvalData()
    if args.root is None:
        raise CLIError(f"--dataset {args.dataset} needs --root PATH (the local copy of the dataset)")
    if any(t.name != "F" for t in tables):
        raise CLIError(f"--dataset {args.dataset}: only Table F (per category) evaluates on a public dataset")
    return tables, rows, EvalData(args.dataset, str(args.root))


@command("bench", help="one of the paper's tables (A-F) with one command: train, evaluate, table.md, chart",
         description=BENCH, arguments=_arguments,
         settings=Settings(_presets, "cpu", "bench",
                           what="the training and evaluation budget of every row (BenchPreset: experiment, eval): tiny "
                           "(tests, seconds a row), cpu (a whole table in about 3 hours on a 2-core CPU), paper "
                           "(Appendix A, for a GPU); a preset changed by --config or --set is recorded as 'custom'",
                           example="eval.limit=16 experiment.gs.train.epochs=5"))
def cmd_bench(args) -> int:
    """``chord bench``: train, evaluate and report the rows of the paper's tables named; draw their bar charts."""
    from chord.bench.harness import run_table, table_tag
    from chord.bench.table_report import chart_series, table_lines
    from chord.bench.tables import POSE_LABELS
    from chord.train.chord import SampleCache
    from chord.viz.charts import Bars, bar_charts

    tables, rows, eval_data = _tables(args)
    config = resolve_config(args)
    changed = config != args.config_presets[args.preset]
    preset = config if changed else args.preset  # run_table records a changed preset as "custom"
    name = f"{args.preset}, changed" if changed else args.preset
    cache = SampleCache()  # one process: the tables' G_S rows share their prepared samples
    for table in tables:
        records = run_table(table, args.data, args.out, preset, args.priors, progress=not args.no_progress,
                            rows=rows, seed=args.seed, eval_data=eval_data, cache=cache)
        lines = table_lines(table, records)
        panels = [Bars(*chart_series(table, lines, pose), title=POSE_LABELS[pose], ylabel="Chamfer distance (mm²)")
                  for pose in table.poses]
        folder = args.out / table_tag(table, args.seed, eval_data)
        seed = "" if args.seed is None else f", G_S seed {args.seed}"
        bar_charts(panels, folder / "chart.png", f"Table {table.name}: {table.title} (preset {name}{seed})")
        print((folder / "table.md").read_text())
        print(f"wrote {folder}/results.csv, table.md, chart.png; {args.out}/rows/ (one record per row), runs/")
    return 0
