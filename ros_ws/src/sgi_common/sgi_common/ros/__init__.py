"""The thin rclpy layer of sgi_common: the only part of the package that imports rclpy.

- :mod:`sgi_common.ros.qos`: ``profile(kind)``, the QoS of each
  :class:`~sgi_common.topics.QosKind`.
- :mod:`sgi_common.ros.parameters`: declare a node's :class:`~sgi_common.params.ParamSpec`
  table with descriptors; refuse bad sets with the reason.
- :mod:`sgi_common.ros.diagnostics`: build and publish ``diagnostic_msgs`` statuses.
- :mod:`sgi_common.ros.service`: call a service with a deadline, typed timeout errors.
- :mod:`sgi_common.ros.node_runner`: ``run_node()``, every node's ``main()``.

Nothing in :mod:`sgi_dem` or :mod:`sgi_analysis` may import this package.
"""
