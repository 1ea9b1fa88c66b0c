"""Deserializing any CDR topic of a recording with the message definitions stored in the file
itself (no ROS, no installed message packages): each ros2msg schema, the root definition with its
dependencies under lines of 80 '=' and 'MSG: pkg/Type', is parsed by rosbags into one typestore."""

from __future__ import annotations

from typing import Callable, Optional

from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_typestore, get_types_from_msg

from .reader import Recording, StoredSchema
from .schema import SchemaError, split_type


class Undecodable(ValueError):
    """A topic whose messages cannot be turned into numbers; the message says why, in a few words."""


class StoredTypes:
    """The message types one recording defines, registered schema by schema as topics ask for them."""

    def __init__(self, recording: Recording):
        self._recording = recording
        self._store = get_typestore(Stores.EMPTY)
        self._problems: dict[StoredSchema, Optional[str]] = {}  # schema -> why it cannot be used (None: registered)

    def deserializer(self, topic: str) -> Callable[[bytes], object]:
        """A function from one serialized message of topic to its rosbags message object
        (Undecodable when the topic or one of its messages cannot be deserialized)."""
        encoding = self._recording.encodings.get(topic, "")
        if encoding != "cdr":
            raise Undecodable(f"message encoding {encoding!r}, not cdr")
        schema = self._recording.schemas.get(topic)
        if schema is None or not schema.data:
            raise Undecodable("no schema in the file")
        if schema.encoding != "ros2msg":
            raise Undecodable(f"schema encoding {schema.encoding!r}, not ros2msg")
        try:
            package, name = split_type(schema.name)
        except SchemaError:
            raise Undecodable(f"schema name {schema.name!r} is not a message type (pkg/msg/Type)") from None
        type_name = f"{package}/msg/{name}"
        if schema not in self._problems:
            self._problems[schema] = self._register(schema, type_name)
        if self._problems[schema] is not None:
            raise Undecodable(self._problems[schema])
        store = self._store

        def deserialize(data: bytes) -> object:
            try:
                return store.deserialize_cdr(data, type_name)
            except SerdeError as error:
                raise Undecodable(f"a message does not match the stored schema ({error})") from None
            except KeyError as error:  # a field of a type that no definition in the schema gives
                raise Undecodable(f"the stored schema uses {error.args[0]} without defining it") from None

        return deserialize

    def _register(self, schema: StoredSchema, type_name: str) -> Optional[str]:
        """Register the schema's types; None, or why they could not be."""
        try:
            text = schema.data.decode()
        except UnicodeDecodeError:
            return "the stored schema is not UTF-8 text"
        try:
            self._store.register(get_types_from_msg(text, type_name))
        except TypesysError as error:
            return f"the stored schema does not parse or conflicts with another in the file ({error})"
        return None
