//! Built-in ROS 2 (Humble) definitions of the message types corridor reads,
//! for bags that carry none: rosbag2 sqlite3 bags before Iron (version ≤ 7)
//! have no `message_definitions` table. A bag's own definitions always win;
//! these only fill in types it lacks. The vision_msgs layout is version 4
//! (Humble and later: `hypothesis.class_id`, `center.position`).

use std::sync::OnceLock;

use crate::msgdef::{Dialect, Registry};

/// The definitions, in the format of a concatenated `.msg` text.
pub const ROS2_HUMBLE: &str = "\
================================================================================
MSG: sensor_msgs/PointCloud2
std_msgs/Header header
uint32 height
uint32 width
PointField[] fields
bool is_bigendian
uint32 point_step
uint32 row_step
uint8[] data
bool is_dense
================================================================================
MSG: sensor_msgs/PointField
uint8 INT8 = 1
uint8 UINT8 = 2
uint8 INT16 = 3
uint8 UINT16 = 4
uint8 INT32 = 5
uint8 UINT32 = 6
uint8 FLOAT32 = 7
uint8 FLOAT64 = 8
string name
uint32 offset
uint8 datatype
uint32 count
================================================================================
MSG: sensor_msgs/CameraInfo
std_msgs/Header header
uint32 height
uint32 width
string distortion_model
float64[] d
float64[9] k
float64[9] r
float64[12] p
uint32 binning_x
uint32 binning_y
RegionOfInterest roi
================================================================================
MSG: sensor_msgs/RegionOfInterest
uint32 x_offset
uint32 y_offset
uint32 height
uint32 width
bool do_rectify
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: tf2_msgs/TFMessage
geometry_msgs/TransformStamped[] transforms
================================================================================
MSG: geometry_msgs/TransformStamped
std_msgs/Header header
string child_frame_id
Transform transform
================================================================================
MSG: geometry_msgs/Transform
Vector3 translation
Quaternion rotation
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Pose
Point position
Quaternion orientation
================================================================================
MSG: geometry_msgs/PoseWithCovariance
Pose pose
float64[36] covariance
================================================================================
MSG: vision_msgs/Detection2DArray
std_msgs/Header header
Detection2D[] detections
================================================================================
MSG: vision_msgs/Detection2D
std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox2D bbox
string id
================================================================================
MSG: vision_msgs/ObjectHypothesisWithPose
ObjectHypothesis hypothesis
geometry_msgs/PoseWithCovariance pose
================================================================================
MSG: vision_msgs/ObjectHypothesis
string class_id
float64 score
================================================================================
MSG: vision_msgs/BoundingBox2D
vision_msgs/Pose2D center
float64 size_x
float64 size_y
================================================================================
MSG: vision_msgs/Pose2D
vision_msgs/Point2D position
float64 theta
================================================================================
MSG: vision_msgs/Point2D
float64 x
float64 y
================================================================================
MSG: jsk_recognition_msgs/BoundingBoxArray
std_msgs/Header header
BoundingBox[] boxes
================================================================================
MSG: jsk_recognition_msgs/BoundingBox
std_msgs/Header header
geometry_msgs/Pose pose
geometry_msgs/Vector3 dimensions
float32 value
uint32 label
";

/// The built-in registry (parsed once).
pub fn ros2() -> &'static Registry {
    static REG: OnceLock<Registry> = OnceLock::new();
    REG.get_or_init(|| {
        Registry::parse("", ROS2_HUMBLE, Dialect::Ros2).expect("built-in definitions parse")
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_builtin_type_is_complete() {
        for ty in [
            "sensor_msgs/PointCloud2",
            "sensor_msgs/CameraInfo",
            "tf2_msgs/TFMessage",
            "vision_msgs/Detection2DArray",
            "jsk_recognition_msgs/BoundingBoxArray",
        ] {
            super::ros2().check(ty).unwrap();
        }
    }
}
