"""The machinery of a study run, shared by `howwhy reproduce` and every subcommand.

``registry`` (the @study decorator and STUDY_MODULES), ``folder`` (StudyContext, RunOptions and
the run-folder layout, resumable units), ``seeds`` (the one seed rule), ``driver`` (run studies
with progress bars and a report), ``executor`` (local process pool or Ray), ``report``
(report.html) and ``atomic`` (every file the project writes goes through it). Nothing here knows
about a particular chapter.
"""
