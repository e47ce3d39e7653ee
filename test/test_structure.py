# Copyright 2026 damper_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.


"""
The package's shape: no import circle, no function past the complexity bound.

Both read the sources (``ast``), not the imported modules: an import inside a function
counts as an edge too, since it runs as surely as one at the top, only later.
"""

import ast
import os

import damper_ros
import mccabe

PACKAGE = os.path.dirname(os.path.abspath(damper_ros.__file__))
#: McCabe's bound (flake8 --max-complexity): a function past it is split.
MAX_COMPLEXITY = 15


def modules() -> dict[str, str]:
    """Return the package's modules: dotted name -> path."""
    out = {}
    for folder, _, files in os.walk(PACKAGE):
        for f in files:
            if f.endswith('.py'):
                path = os.path.join(folder, f)
                rel = os.path.relpath(path, os.path.dirname(PACKAGE))[:-3].replace(os.sep, '.')
                out[rel.removesuffix('.__init__')] = path
    return out


def imports(name: str, path: str, known: dict) -> set:
    """Return the package modules that module ``name`` imports, anywhere in its body."""
    package = name if path.endswith('__init__.py') else name.rsplit('.', 1)[0]
    out = set()
    for node in ast.walk(ast.parse(open(path, encoding='utf-8').read())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')[:len(package.split('.')) - (node.level - 1)]
                target = '.'.join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ''
            names = [target] + [f'{target}.{a.name}' for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        out |= {n for n in names if n in known and n != name}
    return out


def circles(graph: dict) -> list:
    """Return the strongly connected components of more than one module (Tarjan, 1972)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                found.append(sorted(part))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_no_import_circle():
    known = modules()
    graph = {m: imports(m, p, known) for m, p in known.items()}
    # the walk finds the edges it must: the node's entry imports the node, the node the core
    assert 'damper_ros.ros.node' in graph['damper_ros.ros.entry']
    assert 'damper_ros.core.stream' in graph['damper_ros.ros.node']
    assert circles(graph) == []
    # and it would see one
    assert circles({**graph, 'damper_ros.core.params': {'damper_ros.core.paramfile'}})


def test_no_function_past_the_complexity_bound():
    over = []
    for name, path in sorted(modules().items()):
        tree = compile(open(path, encoding='utf-8').read(), path, 'exec', ast.PyCF_ONLY_AST)
        visitor = mccabe.PathGraphingAstVisitor()
        visitor.preorder(tree, visitor)
        over += [f'{name}: {g.entity} ({g.complexity()})' for g in visitor.graphs.values()
                 if g.complexity() > MAX_COMPLEXITY]
    assert over == [], over


def test_the_node_fits_on_one_screen():
    """
    The node class is ROS wiring only: its decisions are in core/ (outputs, stream, params).

    240 lines: the wiring in three phases, configure, start and stop, that the managed node's
    transitions call (the plain node runs the first two in ``__init__``).
    """
    tree = ast.parse(open(os.path.join(PACKAGE, 'ros', 'node.py'), encoding='utf-8').read())
    node = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == 'DamperNode')
    assert node.end_lineno - node.lineno + 1 <= 240
