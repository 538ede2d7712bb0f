"""The budget rows of the new GNSS sources of paper-1h-hard (micronav.budget's rows, a subset)."""
import json, sys
from micronav import scenario, budget
scn = scenario.load("paper-1h-hard", sys.argv[1:])
rows = []
for k in ("gnss_rate_from_phase", "ionosphere_daytime", "troposphere_altitude", "gnss_sat_clock_short_term"):
    r = budget._row(k, budget.without(scn, [k]))
    rows.append(r)
    print(json.dumps(r), flush=True)
r = budget._row("gnss_all_four", budget.without(scn, ["gnss_rate_from_phase", "ionosphere_daytime", "troposphere_altitude", "gnss_sat_clock_short_term"]))
print(json.dumps(r), flush=True)
