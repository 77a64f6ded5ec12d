"""YAML read under limits: what a configuration or calibration file may make the program do.

``yaml.safe_load`` builds what a file describes: a 1 KB file of nested aliases (a "billion
laughs") describes 10^9 values, which walking the result never finishes, and a mapping may
repeat a key (the last wins, silently; TOML refuses it). :func:`load_yaml` parses with PyYAML's
safe loader, but composes the document first and counts the values it describes with every
alias expanded (the composed nodes, each counted once per reference, without building them),
refuses more than ``max_values``, and refuses a key repeated in one mapping (YAML merge keys
``<<`` excepted: an explicit key overrides a merged one, as YAML says). Every refusal is a
:class:`YamlRefused` (a ``ValueError``) with the line.
"""
from __future__ import annotations

from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, SequenceNode

__all__ = ["MAX_VALUES", "YamlRefused", "load_yaml"]

#: values a file may describe, aliases expanded (a full vehicle configuration has about 300)
MAX_VALUES = 100_000
_MERGE = "tag:yaml.org,2002:merge"


class YamlRefused(ValueError):
    """A YAML text refused by :func:`load_yaml` (the message says why and where)."""


class _Loader(yaml.SafeLoader):
    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == _MERGE:
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                repeated = key in seen
            except TypeError:  # an unhashable key: the safe constructor says so
                break
            if repeated:
                raise YamlRefused(f"line {key_node.start_mark.line + 1}: duplicate key {key!r} "
                                  f"(first on line {seen[key] + 1})")
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def _expanded_values(root: Node, limit: int) -> int:
    """The values ``root`` describes with aliases expanded (stops counting past ``limit``)."""
    memo: dict[int, int] = {}
    stack: list[tuple[Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        if id(node) in memo:
            continue
        kids = ([n for pair in node.value for n in pair] if isinstance(node, MappingNode)
                else list(node.value) if isinstance(node, SequenceNode) else [])
        if children_done or not kids:
            memo[id(node)] = min(limit + 1, 1 + sum(memo[id(k)] for k in kids))
        else:
            stack.append((node, True))
            stack.extend((k, False) for k in kids if id(k) not in memo)
    return memo[id(root)]


def load_yaml(text: str, *, max_values: int = MAX_VALUES) -> Any:
    """The document of ``text`` (``None`` for an empty one); :class:`YamlRefused` for invalid
    YAML, a repeated key, more than ``max_values`` values or nesting deeper than the parser goes."""
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_values(node, max_values) > max_values:
            raise YamlRefused(f"describes more than {max_values:,} values with its aliases expanded; "
                              "not a configuration")
        return loader.construct_document(node)
    except RecursionError:
        raise YamlRefused("nested deeper than the parser allows; no key is that deep") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        raise YamlRefused(f"{where}not valid YAML: {getattr(exc, 'problem', None) or exc}") from None
    finally:
        loader.dispose()
