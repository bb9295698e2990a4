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
The package's exceptions: bad configuration and bad messages.

Both derive from ``ValueError`` so that code written against plain
``ValueError`` keeps working, but a node tells them apart from bugs: only
:class:`ConfigurationError` at start-up becomes the clean exit code 2 with
the reason; any other exception is a bug and crashes with its traceback.
Wrong *types* (a string where a number belongs) raise ``TypeError``.
"""

__all__ = ['ConfigurationError', 'FfSnapError', 'GoalRejected', 'InterfaceError']


class FfSnapError(Exception):
    """Base of the errors this package raises on purpose."""


class ConfigurationError(FfSnapError, ValueError):
    """A parameter or argument is invalid; the message says which and why."""


class InterfaceError(FfSnapError, ValueError):
    """A message does not follow its documented layout or limits."""


class GoalRejected(FfSnapError, ValueError):
    """A runtime goal cannot be executed; the message says why."""
