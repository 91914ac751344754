"""What the plant and the controllers share: parameter schema, state layout, vehicle and
actuator model, message codec, QoS and the rclpy node glue (no plant, no control law)."""
