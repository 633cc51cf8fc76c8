"""Scrape an A²-UAV daemon's /metrics and parse it with the Prometheus
project's own OpenMetrics parser (prometheus_client), as a Prometheus
server would; print each metric family, then its samples, as JSON lines.

    scrape.py http://127.0.0.1:9100/metrics

Exit status 1 with the parser's error if the page is not valid OpenMetrics
text, 2 if the response is not 200 or has another content type.
"""

import json
import sys
import urllib.request

from prometheus_client.openmetrics.parser import text_string_to_metric_families

url = sys.argv[1]
with urllib.request.urlopen(url, timeout=10) as r:
    ctype = r.headers.get("Content-Type", "")
    body = r.read().decode("utf-8")
    if r.status != 200 or not ctype.startswith("application/openmetrics-text"):
        print(f"{url}: HTTP {r.status}, Content-Type {ctype!r}", file=sys.stderr)
        sys.exit(2)
try:
    families = list(text_string_to_metric_families(body))
except Exception as e:  # the parser's own error, as Prometheus would report it
    print(f"{url}: not OpenMetrics text: {e}", file=sys.stderr)
    sys.exit(1)
for f in families:
    print(json.dumps({"family": f.name, "type": f.type}))
    for s in f.samples:
        print(json.dumps({"family": f.name, "type": f.type, "name": s.name,
                          "labels": s.labels, "value": s.value}))
