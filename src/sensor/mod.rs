pub mod velodyne;
