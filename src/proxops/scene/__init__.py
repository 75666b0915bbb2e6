"""The scene: the scene tree and the target model, read by the camera renderer and the viewer."""
