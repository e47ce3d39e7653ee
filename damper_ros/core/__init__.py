"""The numerical core: parameters, the model, input lines, the live stepper, offline runs; no rclpy."""
