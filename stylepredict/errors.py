"""Exception classes of StylePredict: one base, one subclass per kind of failure.

A caller can tell a corrupt log (``IngestError``) from bad tracks (``TracksError``) from a
misconfiguration (``ConfigError``). Every message is one line that names where the problem is.
"""

from __future__ import annotations


class StylePredictError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(StylePredictError, ValueError):
    """A parameter or option is out of range or inconsistent."""


class TracksError(StylePredictError, ValueError):
    """A tracks table breaks the schema or the method's preconditions.

    Args:
        message: what is wrong.
        source: the file (or other origin) of the table, if known.
        episode_id: the episode concerned, if one.
        agent_id: the agent concerned, if one.
        field: the column concerned, if one.
    """

    def __init__(
        self,
        message: str,
        *,
        source: str | None = None,
        episode_id: str | None = None,
        agent_id: str | None = None,
        field: str | None = None,
    ) -> None:
        self.source = source
        self.episode_id = episode_id
        self.agent_id = agent_id
        self.field = field
        where = []
        if source:
            where.append(f"file {source}")
        if episode_id is not None:
            where.append(f"episode {episode_id!r}")
        if agent_id is not None:
            where.append(f"agent {agent_id!r}")
        if field:
            where.append(f"field {field!r}")
        prefix = (", ".join(where) + ": ") if where else ""
        super().__init__(prefix + message)


class IngestError(StylePredictError):
    """A log or dataset file cannot be read into tracks.

    Subclasses (in ``stylepredict.ingest``) say which kind of failure. The message names the
    file, topic, message index and field, as far as they are known.

    Args:
        message: what is wrong.
        file: the path of the file being read.
        topic: the topic (channel) of the message, for logs.
        message_index: 0-based index of the message within its topic (or row for tables).
        field: the field path within the message, e.g. ``objects[3].pose.position.x``.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        topic: str | None = None,
        message_index: int | None = None,
        field: str | None = None,
    ) -> None:
        self.file = file
        self.topic = topic
        self.message_index = message_index
        self.field = field
        self.reason = message
        where = []
        if file:
            where.append(str(file))
        if topic:
            where.append(f"topic {topic}")
        if message_index is not None:
            where.append(f"message {message_index}")
        if field:
            where.append(f"field {field}")
        prefix = (": ".join(where) + ": ") if where else ""
        super().__init__(prefix + message)
