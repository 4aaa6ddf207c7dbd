"""Prometheus metrics (/metrics): counters fed by the state machine's events, gauges read
from the database at scrape time.  One registry per app, so tests can run several."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram
from prometheus_client.core import GaugeMetricFamily

from bakefarm.states import BakeState, JobState

__all__ = ["FarmMetrics"]


class _QueueCollector:
    def __init__(self, farm):
        self.farm = farm

    def collect(self):
        s = self.farm.stats()
        q = GaugeMetricFamily("bakefarm_jobs", "jobs by state", labels=["state"])
        for state in JobState:
            q.add_metric([state.value], s["jobs"].get(state, 0))
        yield q
        yield GaugeMetricFamily("bakefarm_queue_depth", "jobs waiting for a worker",
                                value=s["jobs"].get(JobState.QUEUED, 0))
        yield GaugeMetricFamily("bakefarm_leases_active", "jobs leased right now",
                                value=s["jobs"].get(JobState.LEASED, 0))
        b = GaugeMetricFamily("bakefarm_bakes", "bakes by state", labels=["state"])
        for state in BakeState:
            b.add_metric([state.value], s["bakes"].get(state, 0))
        yield b
        yield GaugeMetricFamily("bakefarm_workers", "workers online (not signed off, seen within a lease)",
                                value=s["workers_online"])
        w = GaugeMetricFamily("bakefarm_workers_by_state", "workers by state", labels=["state"])
        for state, n in s["workers"].items():
            w.add_metric([state], n)
        yield w


class FarmMetrics:
    def __init__(self, farm):
        self.registry = CollectorRegistry(auto_describe=True)
        r = self.registry
        self.leases = Counter("bakefarm_leases", "jobs leased to workers", registry=r)
        self.requeues = Counter("bakefarm_requeues", "jobs put back in the queue", ["reason"], registry=r)
        self.results = Counter("bakefarm_results", "result uploads", ["outcome"], registry=r)
        self.failures = Counter("bakefarm_job_failures", "jobs that failed for good", registry=r)
        self.job_seconds = Histogram("bakefarm_job_seconds", "lease to result, seconds",
                                     buckets=(0.01, 0.05, 0.1, 0.5, 1, 2, 5, 10, 30, 60, 120, 300, 600, 1800),
                                     registry=r)
        self.lease_wait = Histogram("bakefarm_lease_wait_seconds", "time a lease request waited for a job",
                                    buckets=(0.001, 0.005, 0.01, 0.05, 0.1, 0.5, 1, 5, 10, 30, 60), registry=r)
        self.registrations = Counter("bakefarm_worker_registrations", "workers registered", registry=r)
        self.long_polls = Gauge("bakefarm_long_polls_waiting", "lease requests waiting for a job (long polls)",
                                registry=r)
        r.register(_QueueCollector(farm))

    def on_event(self, kind: str, f: dict) -> None:
        if kind == "leased":
            self.leases.inc()
        elif kind in ("requeued", "released"):
            self.requeues.labels(reason=f.get("outcome", "unknown")).inc()
        elif kind == "done":
            self.results.labels(outcome="recorded").inc()
            if f.get("seconds") is not None:
                self.job_seconds.observe(f["seconds"])
        elif kind == "result_identical":
            self.results.labels(outcome="identical").inc()
        elif kind == "failed":
            self.failures.inc()
        elif kind == "worker_registered":
            self.registrations.inc()
