"""tyre_soil_ros: adaptive tyre inflation on deformable soil (Emam et al., 2011) for ROS 2."""

__version__ = '0.1.0'
