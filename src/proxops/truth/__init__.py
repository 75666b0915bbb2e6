"""The truth side: dynamics, thrusters and sensors. Never imported by gnc/."""
