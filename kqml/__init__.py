"""roomsense.kqml: the KQML language, a facilitator server, a context bridge, a client and a reporter.

Works as a KQML library on its own; it never imports roomsense.agents.
"""

from .bridge import ContextBridge
from .client import KqmlClient, Subscription
from .errors import (
    AuthenticationFailed,
    FactRejected,
    KqmlError,
    KqmlSyntaxError,
    LimitError,
    MalformedMessage,
    MessageTooLarge,
    NestingTooDeep,
    ProviderError,
    RemoteError,
    SerializeError,
    TransportError,
    UnknownPredicate,
)
from .memory import MemoryProvider
from .message import Performative
from .patterns import Pattern, PatternIndex, compile_pattern
from .provider import ContextProvider
from .reporter import KqmlReporter
from .server import KqmlServer, KqmlServerThread, ServerConfig
from .syntax import KString, Parser, Quote, SpelledFloat, SpelledInt, dumps, encode_line, loads, loads_all

__all__ = [
    "AuthenticationFailed",
    "ContextBridge",
    "ContextProvider",
    "FactRejected",
    "KString",
    "KqmlClient",
    "KqmlError",
    "KqmlReporter",
    "KqmlServer",
    "KqmlServerThread",
    "KqmlSyntaxError",
    "LimitError",
    "MalformedMessage",
    "MemoryProvider",
    "MessageTooLarge",
    "NestingTooDeep",
    "Parser",
    "Pattern",
    "PatternIndex",
    "Performative",
    "ProviderError",
    "Quote",
    "RemoteError",
    "SerializeError",
    "ServerConfig",
    "SpelledFloat",
    "SpelledInt",
    "Subscription",
    "TransportError",
    "UnknownPredicate",
    "compile_pattern",
    "dumps",
    "encode_line",
    "loads",
    "loads_all",
]
