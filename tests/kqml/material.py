"""KQML messages other KQML systems exchange in their own tests and manuals, and what they read as.

Interop facts only: the message strings (from TRIPS's ``src/KQML/test_kqml.rb``,
``src/Facilitator/test-input.txt`` and facilitator manual in wdebeaum/drum, pykqml's ``tests/``,
and the messages the Companions' ``companionsKQML`` agents and test agent exchange) with the
value roomsense's reader must give for each. Symbols keep their spelling, bars included;
``\\n`` inside a quoted string is an escaped ``n``, as TRIPS's Java and Python readers and pykqml
read it (TRIPS's Ruby and JS readers make it a newline).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from roomsense.kqml.syntax import KString


@dataclass(frozen=True)
class Case:
    origin: str
    text: str
    reads_as: Any


S = KString

# TRIPS src/KQML/test_kqml.rb: atoms and lists that must come back as written
TRIPS_ROUNDTRIP_ATOMS = [
    ("123", 123),
    ("123.456", 123.456),
    ("foo", "foo"),
    ("V12345", "V12345"),
    (":foo", ":foo"),
    ("foo::bar", "foo::bar"),
    ("Penn::WP$", "Penn::WP$"),
    ("Penn::|:|", "Penn::|:|"),
    ('"foo bar"', S("foo bar")),
    ('"foo \\"bar\\""', S('foo "bar"')),
    ("(foo bar baz)", ("foo", "bar", "baz")),
    ("(foo :bar baz)", ("foo", ":bar", "baz")),
    (
        "(foo bar :argle bargle :razzle (dazzle root beer))",
        ("foo", "bar", ":argle", "bargle", ":razzle", ("dazzle", "root", "beer")),
    ),
]

_SENTENCES = '"This is a sentence.\\nThis is another sentence\\n"'
_SENTENCES_READ = S("This is a sentence.nThis is another sentencen")

CASES = [
    # TRIPS src/KQML/test_kqml.rb: messages its subscription-pattern and request tests exchange
    Case(
        "trips test_kqml.rb",
        '(request :sender CERNL :reply-with CERNL123 :content (tag :text "Some text" :uttnum 42))',
        (
            "request",
            ":sender",
            "CERNL",
            ":reply-with",
            "CERNL123",
            ":content",
            ("tag", ":text", S("Some text"), ":uttnum", 42),
        ),
    ),
    Case(
        "trips test_kqml.rb",
        f"(request :content (annotate (sequence (string-input {_SENTENCES}) one-sentence-per-line debug-output)))\n",
        (
            "request",
            ":content",
            ("annotate", ("sequence", ("string-input", _SENTENCES_READ), "one-sentence-per-line", "debug-output")),
        ),
    ),
    # TRIPS src/Facilitator/test-input.txt: what a launcher sends the facilitator at start
    Case(
        "trips test-input.txt",
        "(request\n :sender init\n :receiver facilitator\n :content (start-module\n\t   :name keyboard\n"
        "\t   :class TRIPS.KeyboardManager.KeyboardManager\n"
        '\t   :urlclasspath ("/u/trains/2000/5.5/src/KeyboardManager/TRIPS.KeyboardManager.jar"\n'
        '\t\t\t  "/u/trains/2000/5.5/src/KQML/TRIPS.KQML.jar")\n'
        '\t   :argv ("-geometry"\n\t\t  "+0+0")))',
        (
            "request",
            ":sender",
            "init",
            ":receiver",
            "facilitator",
            ":content",
            (
                "start-module",
                ":name",
                "keyboard",
                ":class",
                "TRIPS.KeyboardManager.KeyboardManager",
                ":urlclasspath",
                (
                    S("/u/trains/2000/5.5/src/KeyboardManager/TRIPS.KeyboardManager.jar"),
                    S("/u/trains/2000/5.5/src/KQML/TRIPS.KQML.jar"),
                ),
                ":argv",
                (S("-geometry"), S("+0+0")),
            ),
        ),
    ),
    Case(
        "trips test-input.txt",
        "(request\n :sender init\n :receiver facilitator\n :content (start-module\n\t   :name planviewer\n"
        "\t   :exec /u/trains/2000/5.5/bin/planviewer))",
        (
            "request",
            ":sender",
            "init",
            ":receiver",
            "facilitator",
            ":content",
            ("start-module", ":name", "planviewer", ":exec", "/u/trains/2000/5.5/bin/planviewer"),
        ),
    ),
    # TRIPS facilitator manual (facilitator.man): the facilitator's own messages
    Case("trips facilitator.man", "(register :name myname)", ("register", ":name", "myname")),
    Case("trips facilitator.man", "(register :name M :group G)", ("register", ":name", "M", ":group", "G")),
    Case(
        "trips facilitator.man",
        "(tell :content (module-status ready))",
        ("tell", ":content", ("module-status", "ready")),
    ),
    Case("trips facilitator.man", "(subscribe :content (tell . *))", ("subscribe", ":content", ("tell", ".", "*"))),
    Case(
        "trips facilitator.man",
        "(subscribe :content (tell &key :sender user-input))",
        ("subscribe", ":content", ("tell", "&key", ":sender", "user-input")),
    ),
    Case(
        "trips facilitator.man",
        "(subscribe :content (tell &key :content (word . *)))",
        ("subscribe", ":content", ("tell", "&key", ":content", ("word", ".", "*"))),
    ),
    Case(
        "trips facilitator.man",
        "(request :content (define-group G :parent P))",
        ("request", ":content", ("define-group", "G", ":parent", "P")),
    ),
    Case("trips facilitator.man", "(request :content (chdir DIR))", ("request", ":content", ("chdir", "DIR"))),
    Case(
        "trips facilitator.man", "(request :content (exit :status 0))", ("request", ":content", ("exit", ":status", 0))
    ),
    Case("trips facilitator.man", "(request :content (hide-window))", ("request", ":content", ("hide-window",))),
    Case(
        "trips facilitator.man",
        "(request :content (start-conversation :name N :lang L :sex S))",
        ("request", ":content", ("start-conversation", ":name", "N", ":lang", "L", ":sex", "S")),
    ),
    Case(
        "trips facilitator.man",
        "(broadcast :content (tell :content (hello everyone)))",
        ("broadcast", ":content", ("tell", ":content", ("hello", "everyone"))),
    ),
    # pykqml tests/: reader, list and token tests
    Case("pykqml tests", "(FAILURE :reason INVALID_DESCRIPTION)", ("FAILURE", ":reason", "INVALID_DESCRIPTION")),
    Case(
        "pykqml tests",
        '(REQUEST :CONTENT (REQUEST_TYPE :CONTENT "<ekb>ONT::PROTEIN</ekb>"))',
        ("REQUEST", ":CONTENT", ("REQUEST_TYPE", ":CONTENT", S("<ekb>ONT::PROTEIN</ekb>"))),
    ),
    Case(
        "pykqml tests",
        '(REQUEST :CONTENT (REQUEST_TYPE :CONTENT "<ekb>\U0001f4a9</ekb>"))',
        ("REQUEST", ":CONTENT", ("REQUEST_TYPE", ":CONTENT", S("<ekb>\U0001f4a9</ekb>"))),
    ),
    Case("pykqml tests", '(:hello "")', (":hello", S(""))),
    Case(
        "pykqml tests",
        "(tell :content (w ONT::TOKEN ONT::|TOKEN| ONT::|TOK::EN| :keyword))",
        ("tell", ":content", ("w", "ONT::TOKEN", "ONT::|TOKEN|", "ONT::|TOK::EN|", ":keyword")),
    ),
    # pykqml's KQMLModule: subscribe_tell / subscribe_request and ready
    Case(
        "pykqml kqml_module",
        "(subscribe :content (tell &key :content (word . *)))",
        ("subscribe", ":content", ("tell", "&key", ":content", ("word", ".", "*"))),
    ),
    Case(
        "pykqml kqml_module",
        "(subscribe :content (request &key :content (start-module . *)))",
        ("subscribe", ":content", ("request", "&key", ":content", ("start-module", ".", "*"))),
    ),
    # the Companions (companionsKQML agents, the Companions test agent's commands)
    Case(
        "companions",
        '(register :sender TestAgent :receiver facilitator :content ("socket://127.0.0.1:8950" nil nil 8950))',
        (
            "register",
            ":sender",
            "TestAgent",
            ":receiver",
            "facilitator",
            ":content",
            (S("socket://127.0.0.1:8950"), "nil", "nil", 8950),
        ),
    ),
    Case(
        "companions",
        "(advertise :sender TestAgent :receiver facilitator :reply-with id0 :content "
        "(ask-all :receiver TestAgent :in-reply-to id0 :content (TestAskReturnList ?_input ?return)))",
        (
            "advertise",
            ":sender",
            "TestAgent",
            ":receiver",
            "facilitator",
            ":reply-with",
            "id0",
            ":content",
            (
                "ask-all",
                ":receiver",
                "TestAgent",
                ":in-reply-to",
                "id0",
                ":content",
                ("TestAskReturnList", "?_input", "?return"),
            ),
        ),
    ),
    Case(
        "companions",
        "(achieve :receiver TestAgent :content (task :action (test_achieve data)))",
        ("achieve", ":receiver", "TestAgent", ":content", ("task", ":action", ("test_achieve", "data"))),
    ),
    Case(
        "companions",
        "(achieve :receiver TestAgent :content (task :action (test_achieve_return nil)))",
        ("achieve", ":receiver", "TestAgent", ":content", ("task", ":action", ("test_achieve_return", "nil"))),
    ),
    Case("companions", "(tell :sender TestAgent :content :ok)", ("tell", ":sender", "TestAgent", ":content", ":ok")),
    Case(
        "companions",
        "(achieve :sender NetonianTestAgent :receiver interaction-manager "
        ':content (processKioskUtterance "Where is Professor Forbus?"))',
        (
            "achieve",
            ":sender",
            "NetonianTestAgent",
            ":receiver",
            "interaction-manager",
            ":content",
            ("processKioskUtterance", S("Where is Professor Forbus?")),
        ),
    ),
    Case(
        "companions",
        "(insert :sender TestAgent :receiver session-reasoner "
        ":content (ist-Information GameOntologyMt (distanceBetween hunter2 hunter3 2)))",
        (
            "insert",
            ":sender",
            "TestAgent",
            ":receiver",
            "session-reasoner",
            ":content",
            ("ist-Information", "GameOntologyMt", ("distanceBetween", "hunter2", "hunter3", 2)),
        ),
    ),
    Case(
        "companions",
        "(update :sender TestAgent "
        ":content (:agent TestAgent :uptime (0 0 0 0 1 5) :status :OK :state idle :subscriptions 0))",
        (
            "update",
            ":sender",
            "TestAgent",
            ":content",
            (
                ":agent",
                "TestAgent",
                ":uptime",
                (0, 0, 0, 0, 1, 5),
                ":status",
                ":OK",
                ":state",
                "idle",
                ":subscriptions",
                0,
            ),
        ),
    ),
    # the forms the issue names: barred names with spaces, counted strings (a count is in bytes), comments
    Case(
        "trips lexicon",
        "(tell :content (word ONT::|New York| :lex W::|NEW YORK| Penn::|:|))",
        ("tell", ":content", ("word", "ONT::|New York|", ":lex", "W::|NEW YORK|", "Penn::|:|")),
    ),
    Case(
        "trips ekb",
        '(tell :content (ekb #15"<ekb>\U0001f4a9</ekb> :comment #5"a\nb\\c))',
        ("tell", ":content", ("ekb", S("<ekb>\U0001f4a9</ekb>"), ":comment", S("a\nb\\c"))),
    ),
    Case(
        "lisp comments",
        "; a reply\n(reply ; to whom\n :receiver planner ; the asker\n :content (ok))",
        ("reply", ":receiver", "planner", ":content", ("ok",)),
    ),
]
