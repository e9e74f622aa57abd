#!/usr/bin/env python3
"""Parses a Prometheus text exposition with the reference parser
(prometheus_client) and prints its families as JSON:
{"name": {"type": ..., "samples": [[sample_name, labels, value], ...]}}.

    python parse_metrics.py metrics.txt
"""

import json
import sys

from prometheus_client.parser import text_string_to_metric_families


def main():
    text = open(sys.argv[1], encoding="utf-8").read()
    out = {}
    for fam in text_string_to_metric_families(text):
        out[fam.name] = {
            "type": fam.type,
            "help": fam.documentation,
            "samples": [[s.name, s.labels, s.value] for s in fam.samples],
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
