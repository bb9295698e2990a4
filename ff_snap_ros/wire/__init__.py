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
Messages on the wire: their layouts and their CDR bytes.

:mod:`.layouts` packs, unpacks and validates every message layout of the
loop (stamps, sample indices and epochs with them); :mod:`.cdr` reads and
writes the hot path's messages as CDR bytes, without rclpy message objects.
"""
