"""Prometheus metrics of one app: requests, latencies, revisions, job lag (own registry per app)."""

from __future__ import annotations

import gc

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

LATENCY_BUCKETS_S = (
    0.001,
    0.0025,
    0.005,
    0.01,
    0.025,
    0.05,
    0.1,
    0.25,
    0.5,
    1.0,
    2.5,
    5.0,
    10.0,
    30.0,
)


class Metrics:
    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "embank_http_requests",
            "HTTP requests",
            ("method", "route", "status"),
            registry=self.registry,
        )
        self.latency = Histogram(
            "embank_http_request_duration_seconds",
            "HTTP request latency",
            ("route",),
            buckets=LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self.long_poll_answers = Counter(
            "embank_long_poll_answers",
            "long-polls of revisions answered, by the way in: short (service.watch.long_poll_path) "
            "or app (through the routes)",
            ("way",),
            registry=self.registry,
        )
        self.frozen_objects = Gauge(
            "embank_gc_frozen_objects",
            "objects no garbage collection walks: frozen once a server that owns its process "
            "has started (service.http.collector), 0 otherwise",
            registry=self.registry,
        )
        self.frozen_objects.set_function(gc.get_freeze_count)
        self.revisions = Counter(
            "embank_revisions", "revisions computed by this process", registry=self.registry
        )
        self.machine_input_refused = Counter(
            "embank_machine_input_refused",
            "machine maps, tile manifests, tiles and poses refused before any work, and poses "
            "coalesced over machine_pose_hz (service.ros.machine_input), by reason",
            ("site", "reason"),
            registry=self.registry,
        )
        self.job_seconds = Histogram(
            "embank_job_duration_seconds",
            "time to run one job",
            buckets=LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self.job_lag = Histogram(
            "embank_job_lag_seconds",
            "from survey accepted to its revision committed",
            buckets=LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self.jobs_pending = Gauge(
            "embank_jobs_pending", "pending jobs in the database", registry=self.registry
        )
        self.oldest_pending = Gauge(
            "embank_job_oldest_pending_seconds",
            "age of the oldest pending job",
            registry=self.registry,
        )

    def render(self) -> bytes:
        return generate_latest(self.registry)
