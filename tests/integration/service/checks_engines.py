"""Real design engines whose design checks are slow or fail, for the tests of the checks
that follow a revision (test_checks_follow.py): passed into create_app in process, or named
by EMBANK_DESIGN_ENGINE for a served process (this folder is on its PYTHONPATH)."""

from __future__ import annotations

import os
import threading
import time

from embank.service.pipeline.engine import CheckReport, DesignPackageEngine

SLEEP_ENV = "EMBANK_TEST_CHECKS_SLEEP_S"  # SleepingChecksEngine's sleep, seconds


class GatedChecksEngine(DesignPackageEngine):
    """The real engine; its checks begin (``began`` is set) and then wait for ``gate``."""

    def __init__(self) -> None:
        super().__init__()
        self.began = threading.Event()
        self.gate = threading.Event()

    def check_report(self, spec_doc, **revision) -> CheckReport:
        self.began.set()
        self.gate.wait()
        return super().check_report(spec_doc, **revision)


class SleepingChecksEngine(DesignPackageEngine):
    """The real engine; its checks sleep SLEEP_ENV seconds (an hour by default) first."""

    def check_report(self, spec_doc, **revision) -> CheckReport:
        time.sleep(float(os.environ.get(SLEEP_ENV, "3600")))
        return super().check_report(spec_doc, **revision)


class FailingChecksEngine(DesignPackageEngine):
    """The real engine; its checks fail."""

    def check_report(self, spec_doc, **revision) -> CheckReport:
        raise ValueError("the soil table has no loam")
