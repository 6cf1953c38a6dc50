"""The analysis's front end in time blocks, in memory bounded by a block rather than by the log.

A log is read block by block (``ftaudit.ingest.LogBlocks``) in passes: the first takes every
stream's stamps (``survey``: the grid, the streams' timing, the samples that carry values),
the next gather the rows the velocities' lag and the F/T clock offset are fitted on (the
whole-log fits' own rows, evenly strided over the log) and fit them, the last makes each
block's joint grid, expected wrenches and residuals with those estimates (``front``). Every
block is made on its own rows and a halo of rows either side (the acceleration's window, the
lag's shift), so that its samples are the whole-log analysis's, row for row (``blockgrid``).
"""

from ftaudit.streamed.front import FrontBlock, FrontEnd, front_end

__all__ = ["FrontBlock", "FrontEnd", "front_end"]
