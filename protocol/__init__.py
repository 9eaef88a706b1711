"""stairgrasp wire protocol v1: strict message types, the binary frame, key expressions, typed errors.

Layer 1 of 4 (``protocol <- services <- adapters <- clients``): wire types only, pydantic v2 models and the
array codec; no numpy algorithms, no Zenoh sessions, nothing of the other layers.
"""

from .arrays import ALLOWED_DTYPES, ArraySpec
from .codec import KINDS, MAX_MESSAGE_BYTES, PROTOCOL, VERSION, Decoded, Envelope, decode, encode, new_request_id
from .errors import ErrorCode, ProtocolError
from .keys import alive_key, alive_pattern, progress_key, robot_description_key, service_key
from .messages import *  # noqa: F403
from .messages import __all__ as _messages_all

__all__ = [
    "ALLOWED_DTYPES", "ArraySpec", "KINDS", "MAX_MESSAGE_BYTES", "PROTOCOL", "VERSION", "Decoded", "Envelope",
    "decode", "encode", "new_request_id", "ErrorCode", "ProtocolError", "alive_key", "alive_pattern",
    "progress_key", "robot_description_key", "service_key", *_messages_all,
]
