"""Occupancy-grid maps (ROS map_server, MAPF benchmark, plain images) to worlds: readers, polygons, conversion."""
