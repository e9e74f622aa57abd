#!/usr/bin/env python3
"""Checks an OpenAPI document with openapi-spec-validator, then checks real
response bodies against the schemas it declares (JSON Schema 2020-12, which
OpenAPI 3.1 schemas are). Prints JSON for the Rust test.

    python validate_openapi.py openapi.json World=world.json Node=node.json ...
"""

import json
import sys

from jsonschema import Draft202012Validator
from openapi_spec_validator import validate


def main():
    spec = json.load(open(sys.argv[1], encoding="utf-8"))
    validate(spec)  # raises on an invalid document
    checked = {}
    for arg in sys.argv[2:]:
        name, path = arg.split("=", 1)
        body = json.load(open(path, encoding="utf-8"))
        schema = dict(spec)
        schema["$ref"] = f"#/components/schemas/{name}"
        errors = [f"{'/'.join(map(str, e.absolute_path))}: {e.message}"
                  for e in Draft202012Validator(schema).iter_errors(body)]
        checked[name] = errors
    print(json.dumps({"valid": True, "openapi": spec["openapi"], "paths": len(spec["paths"]),
                      "bodies": checked}))


if __name__ == "__main__":
    main()
