"""Run plumbing shared by every trainer: the run directory (claim, lock, clear), the atomic checkpoint,
the loggers, the history each logger gets once, and the source commit a result records."""
