"""The archive's schema records: protobuf ``FileDescriptorSet``s, and message classes built
from them the way a reader of the file builds its own.

``ss2d.World`` is ours and derives from ``pipeline.schema``. ``foxglove.SceneUpdate`` and
what it uses come from Foxglove's own package (``foxglove_schemas_protobuf``), not a copy:
the descriptor set is the package's files in dependency order (Timestamp and Duration
included), so a new release of Foxglove's schemas is a dependency bump.

Examples
--------
>>> [f.name for f in message_class(WORLD_SCHEMA_NAME).DESCRIPTOR.fields][:4]
['cycle', 'x', 'y', 'pos_count']
>>> [f.name for f in message_class(SCENE_SCHEMA_NAME).DESCRIPTOR.fields]
['deletions', 'entities']
"""

from __future__ import annotations

from functools import lru_cache

from pipeline import schema

#: the encoding of the schema records and the messages (MCAP's names)
ENCODING = "protobuf"
WORLD_SCHEMA_NAME = "ss2d.World"
SCENE_SCHEMA_NAME = "foxglove.SceneUpdate"
#: field number of ``cycle`` in ``ss2d.World``; ``schema.FIELDS[j]`` is number
#: ``FIRST_FIELD_NUMBER + j``
CYCLE_FIELD_NUMBER = 1
FIRST_FIELD_NUMBER = 2


@lru_cache(maxsize=None)
def world_descriptor() -> bytes:
    """Serialized ``FileDescriptorSet`` of ``ss2d.World``, derived from ``pipeline.schema``:
    ``fixed32 cycle = 1`` then one packed ``repeated float`` per field of ``schema.FIELDS``
    (numbers 2..9), each holding the 23 objects in ``schema.OBJECTS`` order; NaN = unknown."""
    from google.protobuf import descriptor_pb2 as pb

    fs = pb.FileDescriptorSet()
    fd = fs.file.add(name="ss2d/World.proto", package="ss2d", syntax="proto3")
    m = fd.message_type.add(name="World")
    m.field.add(name="cycle", number=CYCLE_FIELD_NUMBER, type=pb.FieldDescriptorProto.TYPE_FIXED32,
                label=pb.FieldDescriptorProto.LABEL_OPTIONAL)
    for j, name in enumerate(schema.FIELDS):
        f = m.field.add(name=name, number=FIRST_FIELD_NUMBER + j, type=pb.FieldDescriptorProto.TYPE_FLOAT,
                        label=pb.FieldDescriptorProto.LABEL_REPEATED)
        f.options.packed = True
    m.options.SetInParent()
    fd.options.SetInParent()
    return fs.SerializeToString()


def _with_dependencies(fd, seen: set[str], out: list) -> None:
    """``fd`` after every file it imports (a descriptor pool adds a file after its imports)."""
    for dep in fd.dependencies:
        if dep.name not in seen:
            _with_dependencies(dep, seen, out)
    if fd.name not in seen:
        seen.add(fd.name)
        out.append(fd)


@lru_cache(maxsize=None)
def scene_descriptor() -> bytes:
    """Serialized ``FileDescriptorSet`` of ``foxglove.SceneUpdate``: Foxglove's
    ``foxglove/SceneUpdate.proto`` and every file it imports, from ``foxglove_schemas_protobuf``."""
    from foxglove_schemas_protobuf import SceneUpdate_pb2
    from google.protobuf import descriptor_pb2 as pb

    files: list = []
    _with_dependencies(SceneUpdate_pb2.DESCRIPTOR, set(), files)
    fs = pb.FileDescriptorSet()
    for fd in files:
        fd.CopyToProto(fs.file.add())
    return fs.SerializeToString()


DESCRIPTORS = {WORLD_SCHEMA_NAME: world_descriptor, SCENE_SCHEMA_NAME: scene_descriptor}


@lru_cache(maxsize=None)
def message_class(name: str):
    """A google.protobuf message class for ``ss2d.World`` or ``foxglove.SceneUpdate``, built in
    a pool of its own from the descriptor set the archive stores (what a reader of the file
    would build from its schema record)."""
    from google.protobuf import descriptor_pb2 as pb
    from google.protobuf import descriptor_pool, message_factory

    fs = pb.FileDescriptorSet.FromString(DESCRIPTORS[name]())
    pool = descriptor_pool.DescriptorPool()
    for fd in fs.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
