"""`ppad report`: the constraint-violation report of a plans file, raw vs refined.

`build_report` evaluates the plans (`ppad_opt.evaluation.evaluate`) and writes, into one folder: a
per-sample CSV with every constraint of the raw and the refined plan side by side and the
solver's status (`rows`), histograms of each constraint raw vs refined and BEV pictures of the
worst samples (`plots`, `ppad_opt.viz`), and a summary in Markdown and HTML (`document`).
"""

from ppad_opt.report.build import ReportResult, build_report

__all__ = ["ReportResult", "build_report"]
