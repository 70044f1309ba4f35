"""The topics a rosbridge (or the local relay) knows, asked through rosapi."""

from __future__ import annotations


def relay_topics(relay) -> list[str]:
    """rosapi's topic list of the relay (a RelayThread): advertised or subscribed."""
    import roslibpy

    ros = roslibpy.Ros("127.0.0.1", relay.port)
    ros.run(10)
    try:
        return ros.get_topics()
    finally:
        ros.close()
