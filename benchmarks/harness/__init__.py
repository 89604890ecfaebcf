"""The run machinery of the benchmarks, with one public API.

Commands (``benchmarks.table5``, ``benchmarks.table4``, the studies) import from here only:

* :mod:`.runner`: controllers x paired trials, in supervised worker processes or on Dask;
* :mod:`.workers`: the supervised workers (a crash, exit or hang is one failed trial);
* :mod:`.records`: trial identities, the ``trials.jsonl`` schema (validated, appended
  atomically, resumable), the lock on a run's folder and its ``config.json``;
* :mod:`.cli`: the options the table commands share, one-line usage errors (exit 2);
* :mod:`.aggregate`: means, standard deviations and paired tests of the records;
* :mod:`.report`: CSV and markdown pieces, the provenance footer;
* :mod:`.provenance`: code revision, packages, machine and load of a run; ``write_json``;
* :mod:`.seeds`: the root seeds, disjoint per procedure;
* :mod:`.rows`: which controllers make up Table 5, under which labels.

Importing this package has no side effects and imports neither CasADi nor a controller.
"""

from . import provenance, runner, seeds, workers
from .aggregate import (
    PAIRED_METRICS, TRACKING_STATS, is_ok, paired_tests, plan_records, summarize, summarize_tracking,
)
from .cli import (
    DEFAULT_SCENARIO, MAX_TRIALS, QUICK_OVERRIDES, QUICK_TRIALS, OneLineParser,
    add_common_arguments, add_companion_argument, hold_out_dir, nonneg_int, out_dir, parse_params,
    positive_int, report_incomplete, report_warnings, resolve_plan, run_settings,
)
from .provenance import collect, finish, git_label, git_revision, jsonable, write_json
from .records import (
    TRIALS_FILE, OutDirBusy, OutDirLock, append_record, canonical_json, load_records, make_config,
    params_hash, read_records, record_key, trial_key, validate_record, write_started_config,
)
from .report import (
    CSV_COLUMNS, DATA, TIMING_COLUMNS, TRACKING_COLUMNS, failures_md, footer_md, num, pm, write_csv,
)
from .rows import TABLE5_ROWS, row_label, table5_names
from .runner import (
    MAX_JOBS, ControllerSpec, RunOutcome, RunPlan, UsageError, check_out_dir, default_jobs,
    failed_record, make_task, prepare, run, run_trial,
)
from .workers import DEFAULT_TRIAL_TIMEOUT, TrialPool

__all__ = [
    # modules
    "provenance", "runner", "seeds", "workers",
    # running trials
    "ControllerSpec", "RunPlan", "RunOutcome", "UsageError", "prepare", "run", "make_task", "run_trial",
    "check_out_dir", "default_jobs", "failed_record", "MAX_JOBS", "TrialPool",
    "DEFAULT_TRIAL_TIMEOUT",
    # records
    "TRIALS_FILE", "canonical_json", "params_hash", "record_key", "trial_key", "load_records",
    "make_config", "plan_records", "validate_record", "read_records", "append_record",
    "write_started_config", "OutDirLock", "OutDirBusy",
    # command line
    "OneLineParser", "positive_int", "nonneg_int", "add_common_arguments", "add_companion_argument",
    "out_dir",
    "parse_params", "resolve_plan", "report_incomplete", "QUICK_OVERRIDES", "QUICK_TRIALS",
    "DEFAULT_SCENARIO", "MAX_TRIALS", "hold_out_dir", "report_warnings", "run_settings",
    # aggregation and report
    "PAIRED_METRICS", "is_ok", "summarize", "paired_tests", "CSV_COLUMNS", "TIMING_COLUMNS",
    "TRACKING_STATS", "TRACKING_COLUMNS", "summarize_tracking",
    "DATA", "write_csv", "pm", "num", "failures_md", "footer_md",
    # provenance
    "collect", "finish", "git_label", "git_revision", "jsonable", "write_json",
    # Table 5 rows
    "TABLE5_ROWS", "table5_names", "row_label",
]
