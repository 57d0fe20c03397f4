"""The KUKA arm's model: its kinematics and gripper, and the RSI codec its controller speaks."""
