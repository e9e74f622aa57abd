#!/usr/bin/env python3
"""Discovers the corridor gRPC API with server reflection alone (no generated
stubs, no .proto files) and calls it: lists the services, resolves
corridor.v1.WorldState/GetSnapshot's messages from the server's descriptors,
builds a request dynamically and sends it. Prints JSON for the Rust test.

    python reflection_client.py 127.0.0.1:50051 [TOKEN]
"""

import json
import sys

import grpc
from google.protobuf import descriptor_pool, json_format, message_factory
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import ProtoReflectionDescriptorDatabase


def main():
    addr = sys.argv[1]
    metadata = (("authorization", f"Bearer {sys.argv[2]}"),) if len(sys.argv) > 2 else ()
    channel = grpc.insecure_channel(addr)
    grpc.channel_ready_future(channel).result(timeout=10)
    db = ProtoReflectionDescriptorDatabase(channel)
    services = sorted(db.get_services())
    pool = descriptor_pool.DescriptorPool(db)
    world = pool.FindServiceByName("corridor.v1.WorldState")
    method = world.FindMethodByName("GetSnapshot")
    request_cls = message_factory.GetMessageClass(method.input_type)
    response_cls = message_factory.GetMessageClass(method.output_type)
    request = request_cls()
    json_format.ParseDict({"filter": {"classes": ["OBJECT_CLASS_PERSON"]}}, request)
    call = channel.unary_unary(
        f"/{world.full_name}/{method.name}",
        request_serializer=lambda m: m.SerializeToString(),
        response_deserializer=response_cls.FromString,
    )
    snapshot = call(request, timeout=5, metadata=metadata)
    as_dict = json_format.MessageToDict(snapshot, preserving_proto_field_name=True)
    objects = as_dict.get("objects", [])
    print(json.dumps({
        "services": services,
        "methods": {s: [m.name for m in pool.FindServiceByName(s).methods]
                    for s in services if s.startswith("corridor.")},
        "snapshot_objects": len(objects),
        "snapshot_classes": sorted({o.get("object_class", "") for o in objects}),
        "fusion_cycle": int(as_dict.get("fusion_cycle", 0)),
    }))


if __name__ == "__main__":
    main()
