"""`ppad report`: the constraint-violation report of a plans file, raw vs refined.

`build_report` evaluates the plans (`ppad_opt.evaluation.evaluate`) and writes, into one folder: a
per-sample CSV with every constraint of the raw and the refined plan side by side and the
solver's status (`rows`), histograms of each constraint raw vs refined and BEV pictures of the
worst samples (`plots`, `ppad_opt.viz`), and a summary in Markdown and HTML (`document`).
Given a `ppad closedloop` folder it adds the closed-loop part (`closedloop_part`,
`closedloop_plots`); `build_closedloop_report` writes that part alone.
"""

from ppad_opt.report.build import (
    ClosedLoopReportResult,
    ReportResult,
    build_closedloop_report,
    build_report,
)

__all__ = ["ClosedLoopReportResult", "ReportResult", "build_closedloop_report", "build_report"]
