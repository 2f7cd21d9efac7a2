"""Generate the Python gRPC stubs of proto/ into py_client/_gen/ (gitignored): the build step.

    make stubs        # or: python py_client/gen_proto.py

writes py_client/_gen/rollout/v1/rollout_pb2.py and rollout_pb2_grpc.py with grpcio-tools'
bundled protoc (no system protoc needed). Nothing else generates them: py_client.client loads
them (as ``rollout.v1.rollout_pb2``, with py_client/_gen on sys.path) and raises an error
naming this command where they are missing or older than the .proto. Exits non-zero with
protoc's message if the proto does not compile.
"""

from __future__ import annotations

import sys
from pathlib import Path

from grpc_tools import protoc

REPO_ROOT = Path(__file__).resolve().parent.parent
PROTO_ROOT = REPO_ROOT / "proto"
GEN_DIR = Path(__file__).resolve().parent / "_gen"


def main() -> int:
    protos = sorted(PROTO_ROOT.rglob("*.proto"))
    if not protos:
        print(f"gen_proto: no .proto file under {PROTO_ROOT}", file=sys.stderr)
        return 1
    GEN_DIR.mkdir(parents=True, exist_ok=True)
    args = [
        "grpc_tools.protoc",
        f"-I{PROTO_ROOT}",
        f"--python_out={GEN_DIR}",
        f"--grpc_python_out={GEN_DIR}",
        *[str(p) for p in protos],
    ]
    code = protoc.main(args)
    if code != 0:
        print(f"gen_proto: protoc failed with code {code}", file=sys.stderr)
    return int(code)


if __name__ == "__main__":
    sys.exit(main())
