"""The robot stream transport: the WebSocket protocol, the frame bus, the stream endpoint, robot commands."""
