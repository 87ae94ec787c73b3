"""Reporting: tables, statistics, plots and videos from results files (SPEC §7).

=====================  ==========================================================
module                 holds
=====================  ==========================================================
``stats``              Clopper-Pearson intervals, McNemar's test, latency summaries
``report``             ``report.md`` / ``report.json`` from episode records
``plots``              trajectory, alpha-per-chunk and success-vs-speed figures
``outputs``            everything a run folder gets after ``eval`` / ``report``
``video``              rendered re-runs of chosen episodes, side by side
``video_frames``       captions, panel layout and the atomic MP4/PNG writers
=====================  ==========================================================
"""
