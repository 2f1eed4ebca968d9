//! ROS 2 messages written by the simulator: little-endian CDR (encapsulation 00 01 00 00,
//! alignment relative to the payload after the 4-byte header) and their `.msg` definitions in
//! the rosbag2 `ros2msg` schema form (dependent types after `====…\nMSG: pkg/Type` lines).

/// CDR little-endian writer.
pub struct Cdr {
    pub buf: Vec<u8>,
}

impl Default for Cdr {
    fn default() -> Self {
        Self::new()
    }
}

impl Cdr {
    pub fn new() -> Cdr {
        Cdr {
            buf: vec![0x00, 0x01, 0x00, 0x00],
        }
    }
    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn bool(&mut self, v: bool) {
        self.buf.push(v as u8);
    }
    pub fn i8(&mut self, v: i8) {
        self.buf.push(v as u8);
    }
    pub fn u16(&mut self, v: u16) {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    pub fn bytes_fixed(&mut self, b: &[u8]) {
        self.buf.extend_from_slice(b);
    }
    /// builtin_interfaces/Time from ns since the epoch.
    pub fn time(&mut self, stamp_ns: i64) {
        self.i32(stamp_ns.div_euclid(1_000_000_000) as i32);
        self.u32(stamp_ns.rem_euclid(1_000_000_000) as u32);
    }
    pub fn header(&mut self, stamp_ns: i64, frame_id: &str) {
        self.time(stamp_ns);
        self.string(frame_id);
    }
    pub fn vec3(&mut self, v: [f64; 3]) {
        v.iter().for_each(|&x| self.f64(x));
    }
    pub fn quat(&mut self, q: [f64; 4]) {
        q.iter().for_each(|&x| self.f64(x));
    }
}

/// velodyne_msgs/msg/VelodyneScan: one rotation of packets, each with its own stamp.
pub fn velodyne_scan(stamp_ns: i64, frame_id: &str, packets: &[([u8; 1206], i64)]) -> Vec<u8> {
    let mut c = Cdr::new();
    c.buf.reserve(packets.len() * 1216 + 64);
    c.header(stamp_ns, frame_id);
    c.u32(packets.len() as u32);
    for (data, t) in packets {
        c.time(*t);
        c.bytes_fixed(data);
    }
    c.buf
}

/// sensor_msgs/msg/NavSatFix with a diagonal ENU covariance (type 2).
pub fn nav_sat_fix(
    stamp_ns: i64,
    frame_id: &str,
    status: i8,
    lat_lon_alt: [f64; 3],
    var_enu: [f64; 3],
) -> Vec<u8> {
    let mut c = Cdr::new();
    c.header(stamp_ns, frame_id);
    c.i8(status);
    c.u16(1); // SERVICE_GPS
    lat_lon_alt.iter().for_each(|&x| c.f64(x));
    let cov = [
        var_enu[0], 0.0, 0.0, 0.0, var_enu[1], 0.0, 0.0, 0.0, var_enu[2],
    ];
    cov.iter().for_each(|&x| c.f64(x));
    c.u8(2); // COVARIANCE_TYPE_DIAGONAL_KNOWN
    c.buf
}

/// sensor_msgs/msg/Imu carrying the heading as orientation (ENU), yaw rate, no acceleration.
pub fn imu(
    stamp_ns: i64,
    frame_id: &str,
    q: [f64; 4],
    var_rpy: [f64; 3],
    yaw_rate_rps: f64,
    var_rate: f64,
) -> Vec<u8> {
    let mut c = Cdr::new();
    c.header(stamp_ns, frame_id);
    c.quat(q);
    [
        var_rpy[0], 0.0, 0.0, 0.0, var_rpy[1], 0.0, 0.0, 0.0, var_rpy[2],
    ]
    .iter()
    .for_each(|&x| c.f64(x));
    c.vec3([0.0, 0.0, yaw_rate_rps]);
    [var_rate, 0.0, 0.0, 0.0, var_rate, 0.0, 0.0, 0.0, var_rate]
        .iter()
        .for_each(|&x| c.f64(x));
    c.vec3([0.0; 3]);
    let mut no = [0.0; 9];
    no[0] = -1.0; // REP 145: element 0 = −1 means "not provided"
    no.iter().for_each(|&x| c.f64(x));
    c.buf
}

/// can_msgs/msg/Frame (standard 11-bit id, data frame).
pub fn can_frame(stamp_ns: i64, frame_id: &str, id: u32, data: [u8; 8], dlc: u8) -> Vec<u8> {
    let mut c = Cdr::new();
    c.header(stamp_ns, frame_id);
    c.u32(id);
    c.bool(false);
    c.bool(false);
    c.bool(false);
    c.u8(dlc);
    c.bytes_fixed(&data);
    c.buf
}

/// geometry_msgs/msg/TwistStamped in base_link.
pub fn twist_stamped(
    stamp_ns: i64,
    frame_id: &str,
    linear: [f64; 3],
    angular: [f64; 3],
) -> Vec<u8> {
    let mut c = Cdr::new();
    c.header(stamp_ns, frame_id);
    c.vec3(linear);
    c.vec3(angular);
    c.buf
}

/// One transform of a tf2_msgs/msg/TFMessage.
pub struct Tf<'a> {
    pub parent: &'a str,
    pub child: &'a str,
    pub t: [f64; 3],
    pub q: [f64; 4],
}

pub fn tf_message(stamp_ns: i64, tfs: &[Tf]) -> Vec<u8> {
    let mut c = Cdr::new();
    c.u32(tfs.len() as u32);
    for tf in tfs {
        c.header(stamp_ns, tf.parent);
        c.string(tf.child);
        c.vec3(tf.t);
        c.quat(tf.q);
    }
    c.buf
}

const SEP: &str =
    "================================================================================\n";

fn def(main: &str, deps: &[(&str, &str)]) -> String {
    let mut s = main.to_string();
    for (name, text) in deps {
        s.push_str(SEP);
        s.push_str("MSG: ");
        s.push_str(name);
        s.push('\n');
        s.push_str(text);
    }
    s
}

const HEADER: (&str, &str) = (
    "std_msgs/Header",
    "builtin_interfaces/Time stamp\nstring frame_id\n",
);
const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");
const VEC3: (&str, &str) = ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n");
const QUAT: (&str, &str) = (
    "geometry_msgs/Quaternion",
    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
);

/// (schema name, ros2msg text) of every type the simulator writes.
pub fn schemas() -> Vec<(&'static str, String)> {
    vec![
        (
            "velodyne_msgs/msg/VelodyneScan",
            def(
                "std_msgs/Header header\nVelodynePacket[] packets\n",
                &[HEADER, TIME, ("velodyne_msgs/VelodynePacket", "builtin_interfaces/Time stamp\nuint8[1206] data\n")],
            ),
        ),
        (
            "sensor_msgs/msg/NavSatFix",
            def(
                "uint8 COVARIANCE_TYPE_UNKNOWN = 0\nuint8 COVARIANCE_TYPE_APPROXIMATED = 1\nuint8 COVARIANCE_TYPE_DIAGONAL_KNOWN = 2\nuint8 COVARIANCE_TYPE_KNOWN = 3\nstd_msgs/Header header\nNavSatStatus status\nfloat64 latitude\nfloat64 longitude\nfloat64 altitude\nfloat64[9] position_covariance\nuint8 position_covariance_type\n",
                &[
                    HEADER,
                    TIME,
                    ("sensor_msgs/NavSatStatus", "int8 STATUS_NO_FIX = -1\nint8 STATUS_FIX = 0\nint8 STATUS_SBAS_FIX = 1\nint8 STATUS_GBAS_FIX = 2\nint8 status\nuint16 SERVICE_GPS = 1\nuint16 SERVICE_GLONASS = 2\nuint16 SERVICE_COMPASS = 4\nuint16 SERVICE_GALILEO = 8\nuint16 service\n"),
                ],
            ),
        ),
        (
            "sensor_msgs/msg/Imu",
            def(
                "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
                &[HEADER, TIME, QUAT, VEC3],
            ),
        ),
        (
            "can_msgs/msg/Frame",
            def(
                "std_msgs/Header header\nuint32 id\nbool is_rtr\nbool is_extended\nbool is_error\nuint8 dlc\nuint8[8] data\n",
                &[HEADER, TIME],
            ),
        ),
        (
            "geometry_msgs/msg/TwistStamped",
            def(
                "std_msgs/Header header\nTwist twist\n",
                &[HEADER, TIME, ("geometry_msgs/Twist", "Vector3 linear\nVector3 angular\n"), VEC3],
            ),
        ),
        (
            "tf2_msgs/msg/TFMessage",
            def(
                "geometry_msgs/TransformStamped[] transforms\n",
                &[
                    ("geometry_msgs/TransformStamped", "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"),
                    HEADER,
                    TIME,
                    ("geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation\n"),
                    VEC3,
                    QUAT,
                ],
            ),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;
    use serde_big_array::BigArray;

    #[derive(Deserialize, PartialEq, Debug)]
    struct Time {
        sec: i32,
        nanosec: u32,
    }
    #[derive(Deserialize, PartialEq, Debug)]
    struct Header {
        stamp: Time,
        frame_id: String,
    }
    #[derive(Deserialize)]
    struct Packet {
        stamp: Time,
        #[serde(with = "BigArray")]
        data: [u8; 1206],
    }
    #[derive(Deserialize)]
    struct Scan {
        header: Header,
        packets: Vec<Packet>,
    }
    #[derive(Deserialize, Debug)]
    struct Status {
        status: i8,
        service: u16,
    }
    #[derive(Deserialize, Debug)]
    struct Fix {
        header: Header,
        status: Status,
        latitude: f64,
        longitude: f64,
        altitude: f64,
        position_covariance: [f64; 9],
        position_covariance_type: u8,
    }
    #[derive(Deserialize, Debug)]
    struct Frame {
        header: Header,
        id: u32,
        is_rtr: bool,
        is_extended: bool,
        is_error: bool,
        dlc: u8,
        data: [u8; 8],
    }

    #[test]
    fn scan_matches_cdr_crate() {
        let mut d = [0u8; 1206];
        d[0] = 0xFF;
        d[1205] = 0x28;
        let bytes = velodyne_scan(
            1_700_000_000_123_456_789,
            "velodyne",
            &[(d, 5_000_000_001), (d, -1)],
        );
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        let s: Scan = cdr::deserialize(&bytes).unwrap();
        assert_eq!(
            s.header.stamp,
            Time {
                sec: 1_700_000_000,
                nanosec: 123_456_789
            }
        );
        assert_eq!(s.header.frame_id, "velodyne");
        assert_eq!(s.packets.len(), 2);
        assert_eq!(s.packets[0].stamp, Time { sec: 5, nanosec: 1 });
        assert_eq!(
            s.packets[1].stamp,
            Time {
                sec: -1,
                nanosec: 999_999_999
            }
        );
        assert_eq!(s.packets[1].data[1205], 0x28);
    }

    #[test]
    fn fix_and_frame_match_cdr_crate() {
        let b = nav_sat_fix(10, "gnss", 2, [48.7, 2.2, 100.0], [1e-4, 2e-4, 3e-4]);
        let f: Fix = cdr::deserialize(&b).unwrap();
        assert_eq!((f.status.status, f.status.service), (2, 1));
        assert_eq!((f.latitude, f.longitude, f.altitude), (48.7, 2.2, 100.0));
        assert_eq!(f.position_covariance[4], 2e-4);
        assert_eq!(f.position_covariance_type, 2);
        assert_eq!(f.header.frame_id, "gnss");
        let b = can_frame(10, "can", 0x1A0, [1, 2, 3, 4, 5, 6, 7, 8], 8);
        let fr: Frame = cdr::deserialize(&b).unwrap();
        assert_eq!((fr.id, fr.dlc, fr.data[7]), (0x1A0, 8, 8));
        assert!(!fr.is_rtr && !fr.is_extended && !fr.is_error);
        assert_eq!(fr.header.frame_id, "can");
    }
}
