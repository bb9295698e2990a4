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

"""Shared glue of the nodes: parameters, QoS, executors and ``main()``."""

import math
import os
import sys

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange,
                                ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.executors import ExternalShutdownException
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)

__all__ = ['DATA_QOS', 'INPUT_QOS', 'ParameterError', 'declare',
           'declare_timing', 'make_executor', 'add_matched_service',
           'matched_endpoints', 'reject',
           'result', 'run', 'spin_until', 'value']

#: The loop's own topics: reliable, keep-last 200 and transient-local, so
#: that no sample of the lockstep loop is lost -- not even one published
#: before a reader and writer have finished matching (discovery is
#: asynchronous), which a late reader then still receives.  Readers with the
#: default (volatile) QoS are compatible with these writers.
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: For inputs from other stacks (effort commands): volatile, so that every
#: publisher, whatever its durability, is compatible.
INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}


class ParameterError(ValueError):
    """A parameter set is invalid; the message says which and why."""


def declare(node, name, default, description, read_only=False,
            low=None, high=None, array_type=None):
    """
    Declare a typed parameter with a descriptor (and range if given).

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the parameter.
    name : str
        Parameter name.
    default : bool, int, float, str or list
        Typed default; for a list, ``array_type`` gives the element type
        (so an empty default still has a type).
    description : str
        Text for ``ros2 param describe``, with units.
    read_only : bool
        True where a change at run time makes no sense.
    low, high : number, optional
        Inclusive range (scalars only).
    array_type : type, optional
        Element type of a list parameter.

    Returns
    -------
    The parameter's value.

    """
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if isinstance(default, list):
        kind = array_type or (type(default[0]) if default else float)
        desc.type = {
            bool: ParameterType.PARAMETER_BOOL_ARRAY,
            int: ParameterType.PARAMETER_INTEGER_ARRAY,
            float: ParameterType.PARAMETER_DOUBLE_ARRAY,
            str: ParameterType.PARAMETER_STRING_ARRAY,
        }[kind]
    else:
        desc.type = _TYPES[type(default)]
        if low is not None or high is not None:
            if isinstance(default, float):
                desc.floating_point_range = [FloatingPointRange(
                    from_value=float(-math.inf if low is None else low),
                    to_value=float(math.inf if high is None else high),
                    step=0.0)]
            elif isinstance(default, int) and not isinstance(default, bool):
                desc.integer_range = [IntegerRange(
                    from_value=int(-2 ** 63 if low is None else low),
                    to_value=int(2 ** 63 - 1 if high is None else high),
                    step=0)]
    if isinstance(default, list) and not default:
        # An empty list has no type of its own: declare the type statically;
        # an unset value reads as [].
        from rclpy.parameter import Parameter
        kind = {ParameterType.PARAMETER_BOOL_ARRAY: Parameter.Type.BOOL_ARRAY,
                ParameterType.PARAMETER_INTEGER_ARRAY:
                    Parameter.Type.INTEGER_ARRAY,
                ParameterType.PARAMETER_DOUBLE_ARRAY:
                    Parameter.Type.DOUBLE_ARRAY,
                ParameterType.PARAMETER_STRING_ARRAY:
                    Parameter.Type.STRING_ARRAY}[desc.type]
        value = node.declare_parameter(name, kind, desc).value
        return [] if value is None else list(value)
    return node.declare_parameter(name, default, desc).value


def declare_timing(node, fine=False):
    """
    Declare the parameters every node shares and check them.

    Declares ``joints`` (names, in order), ``ts`` (control period) and, with
    ``fine``, ``substeps`` (fine-grid points per period), all read-only, and
    sets ``node.joints``, ``node.ts``, ``node.ts_ns`` and, with ``fine``,
    ``node.substeps`` and ``node.h_ns``.

    Raises
    ------
    ParameterError
        Duplicate or no joint names, a period that is not a whole number of
        nanoseconds, or a fine step that does not divide it.

    """
    from ff_snap_ros import interfaces as itf
    from ff_snap_ros.core import paper
    node.joints = declare(node, 'joints', ['joint1'], 'Joint names, in '
                          'order.', read_only=True)
    node.ts = declare(node, 'ts', paper.TS, 'Control period [s].',
                      read_only=True, low=1e-6, high=10.0)
    if fine:
        node.substeps = declare(node, 'substeps', paper.SUBSTEPS,
                                'Fine-grid points per period.',
                                read_only=True, low=1, high=10000)
    try:
        if not node.joints or len(set(node.joints)) != len(node.joints):
            raise ValueError('joints must be unique, non-empty names, got %s'
                             % list(node.joints))
        node.ts_ns = itf.period_ns(node.ts)
        if fine:
            node.h_ns = itf.period_ns(node.ts / node.substeps, 'ts/substeps')
            if node.h_ns * node.substeps != node.ts_ns:
                raise ValueError('ts must be a whole number of substeps ns')
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


_INFRA_TOPICS = ('/rosout', '/parameter_events', '/clock')


def matched_endpoints(node):
    """
    Report how many peers each of a node's loop endpoints has matched.

    Returns ``{'pub': {topic: matched readers}, 'sub': {topic: matched
    writers}}`` for every publisher and subscription except the ROS
    infrastructure topics (``/rosout``, ``/parameter_events``, ``/clock``).
    Matching is per reader-writer pair and asynchronous; unlike the graph
    (``count_subscribers``), these counts say that samples will flow.
    """
    return {
        'pub': {p.topic_name: p.get_subscription_count()
                for p in node.publishers
                if p.topic_name not in _INFRA_TOPICS},
        'sub': {s.topic_name: s.get_publisher_count()
                for s in node.subscriptions
                if s.topic_name not in _INFRA_TOPICS},
    }


def add_matched_service(node):
    """Serve :func:`matched_endpoints` as JSON on ``~/matched`` (Trigger)."""
    import json
    from std_srvs.srv import Trigger

    def on_matched(request, response):
        response.success = True
        response.message = json.dumps(matched_endpoints(node))
        return response
    return node.create_service(Trigger, '~/matched', on_matched)


def value(node, name):
    """Return a parameter's value; arrays as lists, an unset array as []."""
    from rclpy.exceptions import ParameterUninitializedException
    try:
        v = node.get_parameter(name).value
    except ParameterUninitializedException:
        return []
    if v is None:
        return []
    if isinstance(v, (list, tuple)) or hasattr(v, 'tolist'):
        return list(v)
    return v


def reject(node, what, reason):
    """
    Refuse one bad message: count it in ``node.rejected`` and say why.

    The warning is throttled to once a second, so a stream of bad messages
    cannot flood the log; the node keeps running on its last valid data.
    """
    node.rejected += 1
    node.get_logger().warn('%s rejected: %s' % (what, reason),
                           throttle_duration_sec=1.0)


def result(ok, reason=''):
    """Return a SetParametersResult."""
    return SetParametersResult(successful=bool(ok), reason=reason)


def make_executor(kind='events', context=None):
    """
    Create an executor: ``'events'`` (EventsExecutor) or ``'single'``.

    EventsExecutor is about 5x faster here; in rclpy 7.1.6 it only fires
    timers when every spin call has a finite timeout, so always spin it
    through :func:`spin_until` or ``spin_once(timeout_sec=...)``.
    """
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return rclpy.executors.SingleThreadedExecutor(context=context)
    raise ValueError("executor must be 'events' or 'single', got %r"
                     % (kind,))


def spin_until(executor, done, timeout, step=0.05):
    """
    Spin with finite timeouts until ``done()`` or ``timeout`` seconds.

    Returns ``done()``.
    """
    import time
    end = time.monotonic() + timeout
    while not done():
        left = end - time.monotonic()
        if left <= 0:
            break
        executor.spin_once(timeout_sec=min(step, left))
    return done()


def run(node_factory, args=None):
    """
    Run a node with the Jazzy ``main()`` idiom and finite-timeout spins.

    The executor is EventsExecutor unless ``FF_SNAP_EXECUTOR=single``.

    Start-up errors (invalid parameters) are printed and exit non-zero;
    Ctrl-C and external shutdown end cleanly, and the node's
    ``shutdown()`` hook (if any) runs before it is destroyed so that logged
    data is flushed.
    """
    node = None
    code = 0
    try:
        rclpy.init(args=args)
        node = node_factory()
        executor = make_executor(os.environ.get('FF_SNAP_EXECUTOR',
                                                'events'))
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as exc:
        print('[ERROR] %s: invalid parameters: %s'
              % (getattr(node_factory, '__name__', 'node'), exc),
              file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            hook = getattr(node, 'shutdown', None)
            if hook is not None:
                hook()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
