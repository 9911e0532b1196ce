"""How a run is made, for every recording of it: what a node runs with, as JSON on a latched
topic (the robot's parameter set: ``robot.advertise_robot``; the controller's and the paths'
here). A recorder that matches late still gets the newest."""
from __future__ import annotations

import json

from std_msgs.msg import String

from lambda_common.topics import latched_qos


def advertise_json(node, topic: str, data: dict, publisher=None):
    """Publish ``data`` as JSON (std_msgs/String) latched on ``topic`` from ``node`` (a managed
    node's publisher is its own: released at cleanup); again through ``publisher``, what the
    first call returned, when the data changed. Returns the publisher."""
    if publisher is None:
        own = getattr(node, 'own', lambda entity: entity)
        publisher = own(node.create_publisher(String, topic, latched_qos()))
    publisher.publish(String(data=json.dumps(data, sort_keys=True, default=float)))
    return publisher
