"""Exceptions with messages a user can act on (they name the file, the key and the fix)."""


class PipelineError(Exception):
    """Base class of the errors this package raises on purpose."""


class BadInput(PipelineError):
    """An input file cannot be used. The message is one line: file, key, reason, fix."""


class ConfigError(PipelineError):
    """A pipeline config or a data file it names is invalid (names the key and the file)."""


class BodyModelError(PipelineError):
    """A body-model file is missing an array, has odd shapes, or holds forbidden objects."""


class RunFailure(PipelineError):
    """The environment stopped a run (a worker process killed, the disk full): exit 1, not
    a usage error. What was finished is kept on disk, so rerunning the command resumes."""


class SyntheticDataWarning(UserWarning):
    """A corpus made with the synthetic body models (not SMPL) is being read. The command
    lines print their own one-line note instead (``cli.common.note_synthetic``)."""


def input_reason(message: str, relpath: str) -> str:
    """The one-line manifest reason of an error about input `relpath`: the message without
    its leading ``relpath: `` (the manifest row names the file already), first line only."""
    if message.startswith(relpath + ": "):
        message = message[len(relpath) + 2:]
    return message.splitlines()[0] if message else message
