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
Programs on top of the nodes: the demo, the ILC tuner, task flexibility.

:mod:`.demo` (console scripts ``demo``, ``basis_table``, ``bode_plot``),
:mod:`.tuner` (``tuner``), :mod:`.flex` (``make flex``) and :mod:`.plots`,
the PNGs of a run.
"""
