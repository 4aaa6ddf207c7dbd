"""A schemathesis pass over every operation of services/openapi.yaml against the real server
(uvicorn, SQLite and PostgreSQL): requests generated from the spec, valid ones and ones that
break it, each answered without a 500, with a documented status, content type and headers,
and a body that matches the spec.  Bounded and deterministic: a fixed number of examples per
operation, derandomized (the same requests every run)."""

from __future__ import annotations

import httpx
import schemathesis
from contractkit import load_spec
from farmkit import SUBMIT_TOKEN, WORKER_TOKEN
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

EXAMPLES = 6  # per operation and generation mode (18 operations: about 200 requests)
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_headers_conformance,
          response_schema_conformance]
SUBMIT_OPS = {"createBake", "cancelBake", "putBlob", "missingBlobs", "getBlob"}
WORKER_OPS = {"leaseJob", "heartbeat", "uploadResult", "reportFailure", "signOff"}


def test_generated_requests_get_no_500_and_answers_that_match_the_spec(start_farm, zone):
    from farmkit import submit_zone

    # long polls end at once (max_wait_s); a bake exists so that lists and leases have rows
    farm = start_farm(max_wait_s=0.1)
    submit_zone(farm.url, zone, None, ("height",))
    r = httpx.post(farm.url + "/api/v1/workers/register", json={"name": "fuzz", "hostname": "h", "version": "1",
                                                                 "threads": 1},
                   headers={"Authorization": f"Bearer {WORKER_TOKEN}"})
    assert r.status_code == 201, r.text
    session = r.json()["session_token"]
    schema = schemathesis.openapi.from_dict(load_spec())
    ran: dict[str, int] = {}
    failures: list[str] = []

    def token(op_id: str) -> str:
        if op_id in SUBMIT_OPS:
            return SUBMIT_TOKEN
        if op_id in WORKER_OPS:
            return session
        return WORKER_TOKEN  # registerWorker; the open calls ignore it

    def fuzz(operation, op_id: str, mode: schemathesis.GenerationMode):
        @settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
                  suppress_health_check=list(HealthCheck), phases=[Phase.explicit, Phase.generate])
        @given(case=operation.as_strategy(generation_mode=mode))
        def call(case):
            case.headers = {**(case.headers or {}), "Authorization": f"Bearer {token(op_id)}"}
            response = case.call(base_url=farm.url, timeout=60)
            ran[op_id] = ran.get(op_id, 0) + 1
            try:
                case.validate_response(response, checks=CHECKS)
            except (Exception, BaseExceptionGroup) as e:  # noqa: BLE001 - every finding of every operation
                failures.append(f"{op_id} ({mode.value}) {response.status_code}: {str(e)[:1500]}")

        try:
            call()
        except Unsatisfiable:
            # nothing to break in a call without parameters or body (listWorkers, metrics)
            assert mode is schemathesis.GenerationMode.NEGATIVE, f"{op_id}: no valid request can be generated"

    for result in schema.get_all_operations():
        operation = result.ok()
        for mode in schemathesis.GenerationMode:
            fuzz(operation, operation.definition.raw["operationId"], mode)
    assert not failures, "\n\n".join(dict.fromkeys(failures))
    assert set(ran) == {op["operationId"] for item in load_spec()["paths"].values() for op in item.values()}
