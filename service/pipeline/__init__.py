"""The revision pipeline: its use cases, the job table, the workers and the undo steps."""
