//! Fusion's parameters, declared once with their defaults and docs (`--set fuse.NAME=V`),
//! grouped by the room that reads them; and the per-class priors they give.

use crate::api::Class;

crate::params! {
    /// Fusion parameters: the gate, matching, the LiDAR's class rules and the class priors
    /// used to complete partly seen boxes (KITTI means).
    pub struct FuseParams {
        // The gate (gate.rs, far.rs for `far_*`).
        /// A detection passes the gate when its IoU with some cluster's box reaches this ...
        pub gate_iou: f32 = 0.5,
        /// ... or its intersection over the smaller of the two boxes does.
        pub gate_ios: f32 = 0.5,
        /// A cluster is a candidate for a detection when this share of its box is inside it.
        pub cover: f32 = 0.5,
        /// A detection no cluster's box matches (gate, cover) takes, and passes the gate on,
        /// a cluster with this share of its points inside its box, when no better-ranked
        /// object took a point there (0: off). A far car merged with a neighbour into one
        /// cluster is a strip of a few rings that only partly overlaps its box.
        pub gate_point_share: f32 = 0.3,
        // Claiming points (claim.rs).
        /// Of the clusters a detection claims from, the one whose image box best fits the
        /// detection's (IoU) sets the object's depth; off: the one with most free points in
        /// the box (a denser pole or hedge half in front of a far car's few returns).
        pub primary_best_fit: bool = true,
        /// A cluster that also holds another, lower-ranked person box at or above the score
        /// threshold (its centre inside the cluster's image box, outside this detection's) is
        /// not taken whole: the detection takes its points inside its box and the next person
        /// the rest (two people walking side by side are one cluster; whole, the first box
        /// took both).
        pub share_people_clusters: bool = true,
        /// A view point belongs to a detection when it projects within this many pixels of
        /// the box.
        pub box_tolerance_px: f32 = 1.0,
        /// Points this far nearer than the object's nearest point still join it (beam
        /// noise, a mirror).
        pub depth_slack_m: f32 = 0.5,
        /// How far behind its nearest point a pedestrian's points may lie.
        pub pedestrian_depth_m: f32 = 1.0,
        /// How far behind its nearest point a cyclist's points may lie.
        pub cyclist_depth_m: f32 = 2.0,
        /// How far behind its nearest point a car's points may lie.
        pub car_depth_m: f32 = 4.5,
        /// How far behind its nearest point a truck's or bus's points may lie.
        pub truck_depth_m: f32 = 10.0,
        /// A whole cluster within that depth joins the object only when it starts within this
        /// of the farthest return already joined, nearest first (a trailer follows its cab; a
        /// car queued behind a truck does not); 0: any cluster within the depth joins.
        pub chain_gap_m: f32 = 1.5,
        /// ... and a car's only while its footprint's shorter side stays at most this (the
        /// widest cars are 2.1 m and no road vehicle may be over 2.55 m): a hedge or a car
        /// parked alongside that half lies in the box is no part of it; nor are out-of-view
        /// returns that would widen it past this (`unseen_parts`; 0: off).
        pub join_max_car_width_m: f32 = 2.5,
        /// How far behind its nearest point any other object's points may lie.
        pub other_depth_m: f32 = 2.5,
        // Class rules (classify.rs).
        /// A person box covering this share of a bicycle box (intersection over the smaller)
        /// is its rider ...
        pub rider_ios: f32 = 0.3,
        /// ... when it is centred over the bicycle (a rider sits between the wheels) and its
        /// top stands above the bicycle box's by at least this share of the bicycle box's
        /// height (a rider's head is 0.4 m or more over a ~1.1 m bicycle; a lower "person" is
        /// a part of the bicycle or something parked beside it).
        pub rider_above_share: f32 = 0.35,
        /// ... and the bicycle box scores at least this (the default operating threshold):
        /// the class rests on the bicycle box, so one the detector barely sees (the
        /// verification floor's boxes reach fusion) does not make a walker a cyclist.
        pub rider_min_bicycle_score: f32 = 0.3,
        /// A bicycle detection with no person box on it is a cyclist only when its points
        /// reach this high above the ground (a bicycle stands ~1.1 m, a rider's head ~1.6 m) ...
        pub rider_min_height_m: f32 = 1.35,
        /// ... and those high points span at most this much along the bicycle (a rider's
        /// shoulders; a wall or a sign behind a parked bicycle is as high and wider); else it
        /// is a bicycle. A person this tall is a cyclist when ...
        pub rider_max_spread_m: f32 = 0.8,
        /// ... its footprint is at least this long (metres; a bicycle is 1.6-1.9 m, partly
        /// seen from 1.2) ...
        pub cyclist_min_length_m: f32 = 1.2,
        /// ... and at most this long (longer is two people) ...
        pub cyclist_max_length_m: f32 = 2.0,
        /// ... across the line of sight: the long side's cosine with the ray under this (a
        /// walker's far returns spread along the ray as a bicycle's do, never across it).
        pub cyclist_across_cos: f32 = 0.5,
        /// A car detection whose points are longer and taller than any car's is a truck (the
        /// output classes have no van; a van is a car) ...
        pub car_size_check: bool = true,
        /// ... longer than this (the longest vans are 5.9-6.0 m) ...
        pub car_max_length_m: f32 = 6.2,
        /// ... and at least this tall above the ground (cars stand 1.4-1.7 m; a car and a
        /// hedge or the next car behind it are as long, at a car's height).
        pub truck_min_height_m: f32 = 1.8,
        // Footprint, heading and 3D box (shape.rs), with the class sizes.
        /// A footprint thinner than this is one face seen: if it runs across the line of sight
        /// it is the object's back or front, not its side (classes without a size prior).
        pub thin_face_m: f32 = 0.4,
        /// A seen side longer than the class's typical width by this much is its length; when
        /// neither is, the side nearer the line of sight is.
        pub length_margin_m: f32 = 0.4,
        /// A face runs across the line of sight when its direction's cosine with the ray is
        /// under this.
        pub across_ray_cos: f32 = 0.5,
        /// Complete partially seen objects to the class's typical size, away from the sensor.
        pub complete_boxes: bool = true,
        /// A car the image's side cuts gets its 3D box (heading, length, front) from its seen
        /// points joined with the scan's returns outside the view that touch them (unseen.rs);
        /// its class, score and point labels stay with what the camera saw.
        pub unseen_parts: bool = true,
        /// An out-of-view return joins when it is this close (metres, 3D) to one already in
        /// (segmentation's `link_distance_m` at short range) ...
        pub unseen_link_m: f32 = 0.45,
        /// ... stands between this ...
        pub unseen_min_height_m: f32 = 0.3,
        /// ... and this height above the car's ground ...
        pub unseen_max_height_m: f32 = 2.5,
        /// ... and lies within this many metres of the seen points' extent.
        pub unseen_reach_m: f32 = 6.0,
        /// A car joined to more than this length (a wall, a hedge, the car behind) keeps the
        /// box of its seen points.
        pub unseen_max_length_m: f32 = 6.0,
        /// Typical car length ...
        pub car_length_m: f32 = 3.9,
        /// ... and width.
        pub car_width_m: f32 = 1.6,
        /// Typical pedestrian length (along the heading) ...
        pub pedestrian_length_m: f32 = 0.8,
        /// ... and width.
        pub pedestrian_width_m: f32 = 0.6,
        /// Typical cyclist length ...
        pub cyclist_length_m: f32 = 1.76,
        /// ... and width.
        pub cyclist_width_m: f32 = 0.6,
        // Which end is the front (facing.rs).
        /// Tell a car's front from its back by the LiDAR's height profile along its length: of
        /// the two ends, the lower is the front (a bonnet); with one end seen, its top against
        /// the car's height (off: every direction is the likelier one, `facing_known` false).
        pub facing_profile: bool = true,
        /// An end of the length is the points within this many metres of it (a bonnet is
        /// 0.9-1.3 m long, so its end zone holds no windscreen).
        pub facing_end_m: f32 = 0.6,
        /// An end is seen when at least this many points lie in it.
        pub facing_end_min_points: usize = 5,
        /// With both ends seen, the lower is the front when their tops differ by this much.
        pub facing_min_step_m: f32 = 0.15,
        /// The near end alone, its top at least this share of the car's height, is the rear
        /// (a hatch, a roof's rear edge, a van's back) ...
        pub facing_rear_share: f32 = 0.85,
        /// ... and at most this share, the front (a bonnet stands at 0.6-0.7 of a car's
        /// height); between them (a saloon's boot) the profile does not say.
        pub facing_front_share: f32 = 0.72,
        /// Without a cue, a car along the road whose centre is more than this many metres
        /// left of the sensor comes towards it, others drive ahead (right-hand traffic); a
        /// negative value, more than its size right of the sensor (left-hand traffic: -2);
        /// 0: away from the sensor.
        pub facing_oncoming_left_m: f32 = 2.0,
        // LiDAR verification of scores (verify.rs), with the class heights.
        /// Weigh each detection by the LiDAR's agreement with its class (gated runs): the
        /// object's score is the camera's moved in log-odds, up where its points and box agree
        /// with the class, down where they contradict it.
        pub verify: bool = true,
        /// When verifying, the detector reports down to this score, so that a detection the
        /// LiDAR supports can rise above the request's threshold.
        pub verify_floor: f32 = 0.05,
        /// Log-odds added to a detection the LiDAR supports ...
        pub support_logit: f32 = 1.0,
        /// ... and taken from one it contradicts.
        pub contradict_logit: f32 = 3.0,
        /// Typical car height (KITTI mean) ...
        pub car_height_m: f32 = 1.53,
        /// ... pedestrian height ...
        pub pedestrian_height_m: f32 = 1.76,
        /// ... and cyclist height, rider included.
        pub cyclist_height_m: f32 = 1.74,
        /// The image box's height at the points' depth (pixels x depth / focal length) below
        /// this share of the class's typical height contradicts it (a 20 px "car" at 8 m) ...
        pub min_box_height_ratio: f32 = 0.6,
        /// ... and above this share too (a "car" box over a building's points).
        pub max_box_height_ratio: f32 = 1.7,
        /// A box too short for its class is not contradicted when something nearer stands
        /// right under it (`largely_occluded_share` of the returns in a band under its bottom
        /// edge, half its height, `occluder_margin_m` nearer): a car behind a hedge shows the
        /// camera its roof only.
        pub short_box_hidden_exempt: bool = true,
        /// Points whose top stands less than this above the ground contradict a pedestrian or
        /// cyclist (a walking child's head is higher).
        pub person_min_height_m: f32 = 1.0,
        /// Points whose median reflectance is above this contradict a pedestrian or cyclist:
        /// skin and clothes reflect diffusely, while the retroreflectors of road posts, signs
        /// and plates return near full scale (KITTI reflectance runs 0-1; off: above 1; a scan
        /// with a return outside 0-1 is on another scale, and the cue is skipped).
        pub person_max_reflectance: f32 = 0.5,
        /// Points reaching higher than this above the ground contradict a car, pedestrian or
        /// cyclist (vans, trucks, poles, trees), as does a box reaching the image's top row
        /// where that row lies higher at the points' depth.
        pub road_user_max_height_m: f32 = 2.3,
        /// A box whose top is within this many pixels of the image's top row reaches it
        /// (detector boxes land a few pixels off an edge).
        pub top_edge_px: f32 = 4.0,
        /// A footprint's end whose corner projects within this of the image's left or right
        /// edge was cut by the view: its box is completed across that edge (what is out of view
        /// is where the rest is), not away from the sensor.
        pub side_edge_px: f32 = 4.0,
        /// The LiDAR supports a class when the box height at the points' depth and the points'
        /// top are both within this factor of the class's typical height.
        pub support_height_factor: f32 = 1.33,
        /// ... and, for a car, when the box is at least this share of the car's typical width
        /// at the points' depth (1.28 m: a car is narrowest from behind, 1.4 m or more, less a
        /// small box's ~10%); a narrower box is a part of a car, or not one, and is not lifted.
        pub support_min_car_width_ratio: f32 = 0.8,
        /// ... and its points spread at least as wide across the line of sight (a car shows
        /// at least its width from any side; a walker's returns ~0.5 m), unless the view cut
        /// them (the box within `side_edge_px` of the image's side) or a nearer thing hides a
        /// part (`partly_occluded_share` of the box's returns `occluder_margin_m` nearer).
        pub support_car_points_width: bool = true,
        // Far road users the camera alone sees (far.rs).
        /// Keep a car, pedestrian or cyclist detection the gate refuses when it is a far road
        /// user the camera alone sees (gated runs): far by its box height, standing on the
        /// LiDAR's ground at that depth, not on a nearer return. It keeps the camera's score
        /// (on the 22 frames: one labelled small car found, none lost; README).
        pub far_camera: bool = true,
        /// Nearer than this (the depth the box height gives for the class's typical height),
        /// a road user leaves a cluster: objects 25 px and taller have 13 returns or more.
        pub far_min_depth_m: f32 = 40.0,
        /// The depth by box height and the depth where the ray through the box's bottom meets
        /// the ground agree within this factor (class heights vary ~10%, a far box's height
        /// and bottom row ~10% each) ...
        pub far_depth_ratio: f32 = 1.25,
        /// ... and at most this share of the returns inside the box lie nearer than that depth
        /// (divided by the factor): more, and the box is on a nearer thing.
        pub far_occluded_share: f32 = 0.5,
        // Sides of cars hidden by nearer clusters (hidden.rs).
        /// Move a side of a car's image box that a nearer cluster covers out to where its
        /// completed 3D box's projection ends, within the occluder: the detector boxes what it
        /// sees, a labeller the whole car.
        pub hidden_sides: bool = true,
        /// A cluster occludes an object when its nearest point is at least this much nearer
        /// than the object's ...
        pub occluder_margin_m: f32 = 1.0,
        /// ... and its image box reaches within this many pixels of the side (a LiDAR cluster's
        /// box is tight on its returns, 1-3 px apart across the image).
        pub occluder_tolerance_px: f32 = 4.0,
        // KITTI occlusion from the LiDAR (visibility.rs).
        /// An object is partly occluded (KITTI 1) when at least this share of the non-ground
        /// returns inside its image box lie `occluder_margin_m` or more nearer than its
        /// nearest point (below it, a few returns at a neighbour's edge: visible, 0) ...
        pub partly_occluded_share: f32 = 0.03,
        /// ... and largely occluded (KITTI 2) when at least this share does: most of what
        /// the box holds is in front of the object.
        pub largely_occluded_share: f32 = 0.5,
    }
}

impl FuseParams {
    /// Typical (length, width) of a class, for box completion; `None` where sizes vary too
    /// much to complete.
    pub(super) fn prior(&self, class: Class) -> Option<(f32, f32)> {
        match class {
            Class::Car => Some((self.car_length_m, self.car_width_m)),
            Class::Pedestrian => Some((self.pedestrian_length_m, self.pedestrian_width_m)),
            Class::Cyclist => Some((self.cyclist_length_m, self.cyclist_width_m)),
            _ => None,
        }
    }

    /// Typical height of a class the LiDAR verifies; `None` for the others.
    pub fn typical_height(&self, class: Class) -> Option<f32> {
        match class {
            Class::Car => Some(self.car_height_m),
            Class::Pedestrian => Some(self.pedestrian_height_m),
            Class::Cyclist => Some(self.cyclist_height_m),
            _ => None,
        }
    }

    /// How far behind the nearest matched point another may lie and still be the same
    /// object.
    pub(super) fn depth_tolerance(&self, class: Class) -> f32 {
        match class {
            Class::Pedestrian => self.pedestrian_depth_m,
            Class::Cyclist => self.cyclist_depth_m,
            Class::Car => self.car_depth_m,
            Class::Truck => self.truck_depth_m,
            _ => self.other_depth_m,
        }
    }

    /// Is a footprint with these sides (the L-shape fit's) wider than any car
    /// (`join_max_car_width_m`, 0: never)?
    pub(super) fn wider_than_a_car(&self, sides: [f32; 2]) -> bool {
        self.join_max_car_width_m > 0.0 && sides[0].min(sides[1]) > self.join_max_car_width_m
    }
}
