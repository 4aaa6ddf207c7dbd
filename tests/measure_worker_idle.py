"""Usage: python tests/measure_worker_idle.py WORKER back|lost N

Idle time after a scheduler restart: the stub goes down when the upload arrives, stays down
until the worker has logged 5 upload retries (default back-off), then comes back.
 'back'  : the lease is still held -> seconds from restart to the upload arriving.
 'lost'  : the lease was lost (heartbeat 409)  -> seconds from restart to the next lease call."""
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_worker_daemon as t


def run(worker, mode):
    tmp = Path(tempfile.mkdtemp())
    stub = t.ProtocolStub(heartbeat_interval=5.0)   # the farm's default heartbeat interval
    geometry = t.city(tmp)
    stub.add_job(t.farm_job(stub, geometry, "m", resolution=32, samples=16)[0])
    stub.upload_faults = ["go down"]
    log = tmp / "d.log"
    env = {**os.environ, "BAKEFARM_WORKER_TOKEN": t.WORKER_TOKEN}
    p = subprocess.Popen([worker, "run", "--server", stub.url, "--cache", str(tmp / "c"), "--wait", "1"],
                         stderr=open(log, "ab"), stdout=subprocess.DEVNULL, env=env)
    def lines():
        return [json.loads(line) for line in log.read_text().splitlines() if line.startswith("{")]

    t.wait_for(lambda: len([entry for entry in lines() if entry.get("call") == "upload"]) >= 5, timeout=300,
               what="5 retries")
    if mode == "lost":
        stub.lost_leases.add("L1")
    n_leases = len(stub.calls_to("/lease"))
    stub.start()
    t0 = time.monotonic()
    if mode == "back":
        stub.wait(lambda: "L1" in stub.results, timeout=300)
    else:
        stub.wait(lambda: len([c for c in stub.calls if c[1].endswith("/lease")]) > n_leases, timeout=300)
    idle = time.monotonic() - t0
    p.kill()
    p.wait()
    stub.stop()
    return idle

worker, mode, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
vals = [run(worker, mode) for _ in range(n)]
print(mode, worker, " ".join(f"{v:.1f}" for v in vals), f"mean {sum(vals)/len(vals):.1f} s")
