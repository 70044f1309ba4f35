"""Where a revision's CPU work runs: in child processes, their arrays in shared memory."""
