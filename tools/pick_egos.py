"""Pick egos the driver was never tuned on: three passenger cars per real map of ../shared/scenarios.

The rule (docs/cosim.md, "Twelve egos nobody tuned on"): vehicles of vClass passenger departing
60-250 s after the scenario's begin (their wanted departure), whose route as SUMO has it at insertion
(so trips count too) is at least 1.2 km long; of those, ordered by departure (then id), the first,
the middle and the last. The scenario's own ego (tools/driving_quality.SHARED_CASES) is left out.
Prints the entries of driving_quality.UNSEEN_EGOS: simulated seconds = departure + route / 8 m/s
+ 120, at most 900. One SUMO per map, each in its own process (libsumo is one SUMO per process).
Usage: python tools/pick_egos.py [MAP ...]   (bologna, hamburg, ingolstadt, monaco; default all)
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import driving_quality as dq  # noqa: E402

DEPART = (60.0, 250.0)  # s after the scenario's begin
MIN_ROUTE = 1200.0  # m
LOOK = 400.0  # s simulated to see them depart

RECORD = r"""
import json, sys
from xml.etree import ElementTree as ET
from pathlib import Path
import libsumo, sumolib
from vdm_traffic.sumo.adapter import sumo_binary
cfg, look = Path(sys.argv[1]), float(sys.argv[2])
root = ET.parse(cfg).getroot()
net = sumolib.net.readNet(str(cfg.parent / root.find(".//net-file").get("value")), withInternal=True)
b = root.find(".//begin")
begin = float(b.get("value")) if b is not None else 0.0
libsumo.start([sumo_binary(), "-c", str(cfg), "--no-step-log", "true", "--no-warnings", "true",
               "--step-length", "0.1", "--end", str(begin + look)])
seen = []
while libsumo.simulation.getTime() < begin + look:
    libsumo.simulationStep()
    for v in libsumo.simulation.getDepartedIDList():
        wanted = libsumo.vehicle.getDeparture(v) - libsumo.vehicle.getDepartDelay(v) - begin
        route = libsumo.vehicle.getRoute(v)
        seen.append((v, libsumo.vehicle.getVehicleClass(v), wanted, sum(net.getEdge(e).getLength() for e in route)))
libsumo.close()
print(json.dumps(seen))
"""


def picks(name: str) -> list[tuple[str, float]]:
    config, own_ego, _ = dq.SHARED_CASES[name]
    proc = subprocess.run([sys.executable, "-c", RECORD, str(dq.SHARED / config), str(LOOK)], capture_output=True,
                          text=True, check=True)
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    cands = sorted((depart, vid, length) for vid, vclass, depart, length in seen
                   if vclass == "passenger" and DEPART[0] <= depart <= DEPART[1] and length >= MIN_ROUTE
                   and vid != own_ego)
    chosen = [cands[0], cands[len(cands) // 2], cands[-1]] if cands else []
    return [(vid, min(900.0, round(depart + length / 8.0 + 120.0, 1))) for depart, vid, length in chosen]


def main() -> int:
    if not dq.SHARED.is_dir():
        print(f"pick_egos: no real maps at {dq.SHARED}", file=sys.stderr)
        return 1
    for name in sys.argv[1:] or list(dq.SHARED_CASES):
        if name not in dq.SHARED_CASES:
            print(f"pick_egos: unknown map {name!r} (one of {', '.join(dq.SHARED_CASES)})", file=sys.stderr)
            return 2
        print(f'    "{name}": (' + ", ".join(f'("{vid}", {duration})' for vid, duration in picks(name)) + "),")
    return 0


if __name__ == "__main__":
    sys.exit(main())
