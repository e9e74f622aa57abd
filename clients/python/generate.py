#!/usr/bin/env python3
"""Generates the Python stubs of corridor.v1 from ../../proto with grpcio-tools.

    python clients/python/generate.py            # into clients/python/ (the package corridor.v1)
    python clients/python/generate.py --out DIR  # anywhere else

The stubs are not committed: they are made from the .proto files, so they
always match the server they came with.
"""

import argparse
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
PROTO_ROOT = HERE.parent.parent / "proto"


def generate(out: pathlib.Path) -> list:
    from grpc_tools import protoc  # grpcio-tools
    import grpc_tools

    protos = sorted((PROTO_ROOT / "corridor" / "v1").glob("*.proto"))
    if not protos:
        raise SystemExit(f"no .proto files under {PROTO_ROOT}/corridor/v1")
    out.mkdir(parents=True, exist_ok=True)
    well_known = pathlib.Path(grpc_tools.__file__).parent / "_proto"
    args = [
        "grpc_tools.protoc",
        f"-I{PROTO_ROOT}",
        f"-I{well_known}",
        f"--python_out={out}",
        f"--pyi_out={out}",
        f"--grpc_python_out={out}",
    ] + [str(p.relative_to(PROTO_ROOT)) for p in protos]
    if protoc.main(args) != 0:
        raise SystemExit("grpc_tools.protoc failed")
    for pkg in (out / "corridor", out / "corridor" / "v1"):
        (pkg / "__init__.py").touch()
    return [p.name for p in protos]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, default=HERE, help="where the package corridor/v1 goes")
    args = ap.parse_args()
    names = generate(args.out)
    print(f"generated corridor.v1 stubs for {', '.join(names)} in {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
