"""YAML from files a user controls, read within a budget.

PyYAML's `safe_load` runs no code, but it still expands aliases without limit (a few hundred
bytes of nested aliases, "billion laughs", become billions of nodes), recurses once per level
of nesting (5,000 nested `[` end in a RecursionError) and keeps the last of two equal keys
without a word. `load_yaml` refuses all three with a `YamlError` that names the line:

- nesting deeper than `MAX_DEPTH` levels;
- aliases whose expansion would make the document more than `MAX_NODES` nodes (a few anchors
  reused for shared defaults stay well below it);
- a key given twice in one mapping (merge keys `<<` still override as YAML says).
"""

from __future__ import annotations

from typing import Any

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import Resolver
from yaml.scanner import Scanner

__all__ = ["MAX_DEPTH", "MAX_NODES", "YamlError", "load_yaml"]

MAX_DEPTH = 64
MAX_NODES = 100_000


class YamlError(ValueError):
    """A YAML text that is malformed or over the budget; the message names the line."""


def _line(node: Node) -> int:
    return int(node.start_mark.line) + 1


class _BudgetComposer(Composer):
    """Composes nodes, refusing nesting deeper than MAX_DEPTH."""

    _depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark  # type: ignore[attr-defined]
                raise YamlError(f"line {mark.line + 1}: nested more than {MAX_DEPTH} levels deep")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _CheckedConstructor(SafeConstructor):
    """SafeConstructor that refuses a key given twice in one mapping."""

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:  # an unhashable key: the base class names it
                continue
            if first is not None:
                raise YamlError(
                    f"line {_line(key_node)}: key {key!r} given twice in one mapping "
                    f"(first on line {first}); remove one"
                )
            seen[key] = _line(key_node)
        return super().construct_mapping(node, deep=deep)


class _Loader(Reader, Scanner, Parser, _BudgetComposer, _CheckedConstructor, Resolver):
    def __init__(self, stream: str) -> None:
        Reader.__init__(self, stream)
        Scanner.__init__(self)
        Parser.__init__(self)
        _BudgetComposer.__init__(self)
        _CheckedConstructor.__init__(self)
        Resolver.__init__(self)


def _expanded_size(root: Node) -> int:
    """How many nodes the document has once every alias is expanded (counted, not built:
    nodes an alias shares are counted once per use, each node's size computed once). A node
    that contains itself (a recursive anchor) counts as over the budget."""
    sizes: dict[int, int] = {}
    stack: list[tuple[Node, bool]] = [(root, False)]
    while stack:  # a post-order walk without recursion
        node, children_done = stack.pop()
        if id(node) in sizes and sizes[id(node)] >= 0:
            continue
        if not children_done:
            sizes[id(node)] = -1  # in progress
            stack.append((node, True))
            stack.extend((c, False) for c in _children(node) if id(c) not in sizes)
            continue
        total = 1
        for child in _children(node):
            size = sizes.get(id(child), -1)
            total += MAX_NODES + 1 if size < 0 else size
        sizes[id(node)] = min(total, MAX_NODES + 1)
    return sizes[id(root)]


def _children(node: Node) -> list[Node]:
    if isinstance(node, SequenceNode):
        return list(node.value)
    if isinstance(node, MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _describe(exc: yaml.YAMLError) -> str:
    """One line: where and what, as in "line 1, column 3: expected ',' or ']' ..."."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None)
    if mark is None or problem is None:
        return " ".join(str(exc).split())
    context = getattr(exc, "context", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}"
    return f"{where}: {problem}" + (f" ({context})" if context else "")


def load_yaml(text: str) -> Any:
    """The value of one YAML document, read safely (no tags that run code) within the budget.
    Raises YamlError for malformed YAML and for text over the budget."""
    try:
        loader = _Loader(text)
    except yaml.YAMLError as exc:  # the reader refuses control characters at once
        raise YamlError(_describe(exc)) from exc
    try:
        root = loader.get_single_node()
        if root is None:
            return None
        if not isinstance(root, ScalarNode) and _expanded_size(root) > MAX_NODES:
            raise YamlError(
                f"line {_line(root)}: its aliases expand to more than {MAX_NODES:,} values "
                "(nested aliases, as in a 'billion laughs' file); write the values out"
            )
        return loader.construct_document(root)
    except YamlError:
        raise
    except yaml.YAMLError as exc:
        raise YamlError(_describe(exc)) from exc
    except (ValueError, OverflowError, TypeError) as exc:  # e.g. an int of 5,000 digits
        raise YamlError(f"a value cannot be read: {' '.join(str(exc).split())}") from exc
    except RecursionError as exc:  # a cycle of aliases the composer let through
        raise YamlError(f"nested more than {MAX_DEPTH} levels deep") from exc
    finally:
        loader.dispose()
