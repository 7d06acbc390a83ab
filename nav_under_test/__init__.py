"""The navigation side: the Navigator interface, the built-in reference VO, adapters for external
pipelines, and the VO-to-MAVLink bridge. Navigators register by name in nav_under_test.registry."""
