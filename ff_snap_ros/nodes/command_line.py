# Copyright 2026 ff_snap_ros maintainers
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
What ``ros2 run`` hands a node: parameters nobody would have read.

rclpy takes a ``--params-file`` section that names no node of the process,
and an override of a parameter the node never declares, without a word:
a file for another node, or a typo in a name, leaves the node on its
defaults in silence.  :func:`check` reads the command line as rcl does
(``--params-file`` files, their node sections with the ``*`` and ``**``
wildcards, ``-p name:=value``) and raises
:class:`~ff_snap_ros.core.errors.ConfigurationError` -- exit 2, the
reason on stderr -- for a file with no section for this node and for a
name this node does not have, with the node that has it when one does.
"""

import difflib
import re

from ff_snap_ros.core.errors import ConfigurationError

__all__ = ['check', 'params_files', 'section_matches']


def params_files(argv):
    """Return the ``--params-file`` paths and ``-p`` names in ``argv``."""
    files, names = [], []
    ros, args = False, list(argv or ())
    for i, a in enumerate(args):
        if a == '--ros-args':
            ros = True
        elif a == '--':
            ros = False
        elif ros and a == '--params-file' and i + 1 < len(args):
            files.append(args[i + 1])
        elif ros and a in ('-p', '--param') and i + 1 < len(args) and \
                ':=' in args[i + 1]:
            names.append(args[i + 1].split(':=', 1)[0])
    return files, names


def section_matches(pattern, fqn):
    """Return whether a params-file section names node ``fqn`` (rcl's rule)."""
    tokens = [t for t in pattern.strip('/').split('/') if t]
    regex = ''
    for t in tokens:
        if t == '**':
            regex += '(?:/[^/]+)*'
        elif t == '*':
            regex += '/[^/]+'
        else:
            regex += '/' + re.escape(t)
    return re.fullmatch(regex or '/', fqn) is not None


def _sections(tree, path=()):
    """Yield ``(node pattern, {parameter: value})`` of a params file."""
    if not isinstance(tree, dict):
        return
    for key, value in tree.items():
        if key == 'ros__parameters':
            yield '/' + '/'.join(p.strip('/') for p in path), _flat(value)
        else:
            yield from _sections(value, path + (str(key),))


def _flat(tree, prefix=''):
    out = {}
    for key, value in (tree or {}).items():
        if isinstance(value, dict):
            out.update(_flat(value, '%s%s.' % (prefix, key)))
        else:
            out['%s%s' % (prefix, key)] = value
    return out


def _tables(this):
    """Return ``{exe: parameter names}`` of the other loop nodes."""
    from ff_snap_ros import bringup
    return {exe: kind.node_class().PARAMETERS.rows
            for exe, kind in bringup.NODES.items() if exe != this}


def _unknown(node, names, where):
    """Return the error text for parameters ``names`` the node lacks."""
    tables = _tables(node.NAME)
    whose = [exe for exe, rows in tables.items()
             if all(n in rows for n in names)]
    if len(names) > 1 and whose:
        said = '%d parameters of %s (%s): a file for %s' % (
            len(names), ' and '.join(whose), ', '.join(names[:6]) +
            (', ...' if len(names) > 6 else ''), whose[0])
    else:
        parts = []
        for name in names[:6]:
            near = difflib.get_close_matches(name, node.PARAMETERS.names, 2)
            owners = [exe for exe, rows in tables.items() if name in rows]
            hint = ' (did you mean %s?)' % ' or '.join(near) if near else ''
            if owners:
                hint += ' (a parameter of %s)' % ', '.join(owners)
            parts.append('%r%s' % (name, hint))
        said = ', '.join(parts) + (', ...' if len(names) > 6 else '')
    fqn = node.get_fully_qualified_name()
    return ('unknown parameter%s %s: %s does not have %s, so nothing would '
            'read %s.  Its parameters: docs/parameters.md (ros2 param list '
            '%s)' % ('' if len(names) == 1 else 's', where, fqn,
                     'it' if len(names) == 1 else 'them', said, fqn))


def check(node, argv):
    """
    Refuse what the command line gives ``node`` that nothing would read.

    Raises
    ------
    ConfigurationError
        A ``--params-file`` with no section for this node, or a name in a
        section for it (``/**`` included: it is every node's) or a ``-p``
        name that the node does not declare.

    """
    import yaml
    fqn = node.get_fully_qualified_name()
    files, names = params_files(argv)
    for path in files:
        try:
            with open(path) as f:
                sections = list(_sections(yaml.safe_load(f)))
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigurationError('params file %s: %s' % (path, exc)) \
                from None
        mine = [(p, v) for p, v in sections if section_matches(p, fqn)]
        if not mine:
            raise ConfigurationError(
                'params file %s has no section for this node, %s (its '
                'sections: %s): its parameters are for another node.  Name '
                'a section %s: (or /** for any node), or give this node its '
                'own file (config/paper/%s.yaml for the paper)'
                % (path, fqn, ', '.join(p for p, _ in sections) or 'none',
                   node.get_name(), node.NAME))
        for pattern, values in mine:
            bad = [n for n in values if not node.has_parameter(n)]
            if bad:
                raise ConfigurationError(_unknown(
                    node, bad, 'in params file %s (section %s%s)' % (
                        path, pattern, ', which every node reads'
                        if pattern in ('/**', '/') else '')))
    bad = [n for n in names if not node.has_parameter(n)]
    if bad:
        raise ConfigurationError(_unknown(node, bad, 'given with -p'))
