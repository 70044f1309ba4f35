"""Watchers: the event hub, the process's event feed, long-polls and shared reads."""
