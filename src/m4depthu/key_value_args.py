"""``KeyValueArgumentParser``: an argparse parser that also takes ``key=value`` tokens.

``m4depthu-train``, ``-eval`` and ``-predict`` are Hydra scripts (``ckpt_path=best.ckpt``); the
argparse scripts (``m4depthu-export-onnx``, ``m4depthu-convert-tf``) build their parser with this
class so that both styles work::

    m4depthu-export-onnx ckpt_path=best.ckpt out=m4depthu.onnx height=384 width=384 check=5
    m4depthu-export-onnx --ckpt best.ckpt --out m4depthu.onnx --height 384 --width 384 --check 5

An argument declared with ``key=`` accepts ``<key>=<value>``; a positional one given by key takes
its place in order (then every positional must be given by key). Errors, argparse's own included,
are one line ``<prog>: error: <message>`` on stderr and exit status 2, as ``m4depthu.errors``
prescribes for the Hydra scripts.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from m4depthu.errors import USER_ERROR_STATUS

#: ``key=value``: the key is an identifier (a path such as ``runs/beta=0.02`` or ``./a=b`` is not).
KEY_VALUE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)=(.*)", re.DOTALL)


class KeyValueArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose arguments may also be given as ``key=value`` tokens."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        # set before argparse's __init__, which adds -h through add_argument
        self.key_actions: dict[str, argparse.Action] = {}
        self.required_keys: dict[str, argparse.Action] = {}
        self.value_options: set[str] = set()  # option strings that consume the next token
        self.unkeyed_positionals = 0
        super().__init__(*args, **kwargs)

    def add_argument(self, *name_or_flags: str, key: str | None = None, **kwargs: Any) -> argparse.Action:
        """``argparse.add_argument`` plus ``key``: the name of its ``key=value`` form.

        A keyed argument that is required (an option with ``required=True`` or a positional) is
        checked after parsing, so that the error names both forms.
        """
        positional = bool(name_or_flags) and name_or_flags[0][:1] not in self.prefix_chars
        required = False
        if key is not None:
            required = kwargs.pop("required", False) or (
                positional and "nargs" not in kwargs and "default" not in kwargs
            )
            if positional and required:
                kwargs["nargs"] = "?"  # given either as a token or by key
            if kwargs.get("help") != argparse.SUPPRESS:
                kwargs["help"] = f"{kwargs.get('help') or ''} [{key}=...]".strip()
        if positional and (self.unkeyed_positionals if key is not None else self.positional_actions()):
            raise ValueError("either every positional argument has a key or none has")
        action = super().add_argument(*name_or_flags, **kwargs)
        if positional and key is None:
            self.unkeyed_positionals += 1
        if action.nargs != 0:
            self.value_options.update(action.option_strings)
        if key is not None:
            if key in self.key_actions:
                raise ValueError(f"key {key!r} declared twice")
            self.key_actions[key] = action
            if required:
                self.required_keys[key] = action
        return action

    def error(self, message: str) -> NoReturn:
        """One line ``<prog>: error: <message>`` on stderr, exit status 2 (no usage block)."""
        print(f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(USER_ERROR_STATUS)

    def parse_known_args(self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None):  # type: ignore[override]
        """Rewrite the ``key=value`` tokens into argparse's form, parse, then check the required keys."""
        argv = self.rewrite(sys.argv[1:] if args is None else list(args))
        parsed, extras = super().parse_known_args(argv, namespace)
        for action in self.required_keys.values():
            if getattr(parsed, action.dest, None) is None:
                self.missing(action)
        return parsed, extras

    def missing(self, action: argparse.Action) -> NoReturn:
        """Report a required argument that was not given, in both of its forms."""
        if action.option_strings:
            other = f"{action.option_strings[0]} ..."
        else:
            position = self.positional_actions().index(action) + 1
            other = f"<{action.dest}> as positional argument {position}"
        self.error(f"missing required argument {self.key_of(action)}=... (or {other})")

    def rewrite(self, argv: Sequence[str]) -> list[str]:
        """``argv`` with every ``key=value`` token replaced by its argparse form (options as
        ``--option=value``, positionals appended in declaration order)."""
        out: list[str] = []
        by_key: dict[argparse.Action, str] = {}
        plain_positionals = 0
        tokens = iter(argv)
        for token in tokens:
            if token == "--":  # everything after it is positional, as in argparse
                rest = list(tokens)
                out += [token, *rest]
                plain_positionals += len(rest)
                break
            if len(token) > 1 and token[0] in self.prefix_chars:
                out.append(token)
                if "=" not in token and token in self.value_options:
                    value = next(tokens, None)  # the option's value, taken as it is
                    if value is not None:
                        out.append(value)
                continue
            match = KEY_VALUE.fullmatch(token)
            if match is None:
                if not self.positional_actions() and not self.unkeyed_positionals:
                    self.error(f"malformed argument {token!r}: expected key=value with a key among {self.key_list()}")
                if token.startswith("="):
                    self.error(f"malformed argument {token!r}: no key before '='")
                out.append(token)
                plain_positionals += 1
                continue
            key, value = match.groups()
            action = self.key_actions.get(key)
            if action is None:
                hint = (
                    f" (if it is a path, write ./{token})"
                    if self.positional_actions() or self.unkeyed_positionals
                    else ""
                )
                self.error(f"unknown key {key!r} in {token!r}: expected one of {self.key_list()}{hint}")
            if value == "":
                self.error(f"malformed argument {token!r}: no value after '='")
            if action in by_key:
                self.error(f"{key} given twice ({key}={by_key[action]} and {token})")
            self.check_value(key, action, value)
            by_key[action] = value
            if action.option_strings:
                out.append(f"{action.option_strings[0]}={value}")
        keyed_positionals = [a for a in self.positional_actions() if a in by_key]
        if keyed_positionals:
            if plain_positionals:
                names = " ".join(f"{self.key_of(a)}=..." for a in self.positional_actions())
                self.error(f"give the positional arguments either all as tokens or all as key=value ({names})")
            for action in self.positional_actions():
                if action not in by_key:
                    self.missing(action)
            if "--" not in out:
                out.append("--")  # a value starting with '-' stays a value
            out += [by_key[a] for a in self.positional_actions()]
        return out

    def check_value(self, key: str, action: argparse.Action, value: str) -> None:
        """Refuse, naming ``key``, a value that ``action``'s type or choices would refuse."""
        try:
            converted = action.type(value) if callable(action.type) else value
        except (TypeError, ValueError, argparse.ArgumentTypeError):
            self.error(f"{key}={value}: not a valid {getattr(action.type, '__name__', 'value')}")
        if action.choices is not None and converted not in action.choices:
            self.error(f"{key}={value}: expected one of {', '.join(map(str, action.choices))}")

    def positional_actions(self) -> list[argparse.Action]:
        """The keyed positional arguments, in declaration order."""
        return [a for a in self.key_actions.values() if not a.option_strings]

    def key_of(self, action: argparse.Action) -> str:
        """The ``key=`` name of ``action``."""
        return next(k for k, a in self.key_actions.items() if a is action)

    def key_list(self) -> str:
        """The accepted keys, comma-separated."""
        return ", ".join(self.key_actions)
