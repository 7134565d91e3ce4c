//! The laws' parameters as the config resolves them and a robot's spec
//! carries them: which law runs ([`Law`]) and its own settings, and the
//! identity-less law's ([`Params`]). Data only: the laws themselves are
//! `swarm-formation`'s.

/// Gains of the negotiation.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Gains {
    pub c1: f64,
    pub mu1: f64,
    pub c3: f64,
    pub mu2: f64,
}

/// Which protocol runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Protocol {
    /// Eqs. (2)–(3): converge to the mean of the initial interpretations.
    Stationary,
    /// Eqs. (4)–(5): follow the informed robots' reference.
    TimeVarying,
}

/// Every parameter of the algorithm; `Default` gives the paper's simulation
/// values.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Params {
    pub r_sense: f64,
    pub r_avoid: f64,
    pub gains: Gains,
    pub kappa1: f64,
    pub kappa2: f64,
    pub kappa3: f64,
    pub kappa4: f64,
    pub protocol: Protocol,
    /// Initial heading interpretation φ_c(t0).
    pub initial_heading: f64,
    /// Initial position interpretation p_c(t0) when every robot starts from
    /// the same one (`[init] interpretation = "common"`); `None`: each robot
    /// starts from its own position, as the paper's eq. (2) case does.
    pub initial_position: Option<[f64; 2]>,
    /// Adds the mean-shift exploration term (`[formation] explore`, beyond
    /// the paper; off by default: the paper's law).
    pub explore: bool,
    /// Its gain (`[formation] explore_gain`).
    pub explore_gain: f64,
}

/// The default `explore_gain`.
pub const EXPLORE_GAIN: f64 = 25.0;

impl Default for Params {
    fn default() -> Params {
        Params {
            r_sense: 2.5,
            r_avoid: 1.5,
            gains: Gains { c1: 1.5, mu1: 3.0, c3: 0.8, mu2: 1.5 },
            kappa1: 30.0,
            kappa2: 100.0,
            kappa3: 80.0,
            kappa4: 1.0,
            protocol: Protocol::Stationary,
            initial_heading: 0.0,
            initial_position: None,
            explore: false,
            explore_gain: EXPLORE_GAIN,
        }
    }
}

/// The control law, with the parameters only it reads.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Law {
    /// Sun, Xu, Liu and Lü: negotiation plus eqs. (7)–(10) (`FormationBrain`).
    #[default]
    IdentityLess,
    /// The mean-shift baseline of Sun et al. 2023 (`MeanShiftBrain`).
    MeanShift(mean_shift::Params),
    /// The identity-based baseline: a central planner's goals
    /// (`AssignmentBrain`, the goals of `plan`).
    Assignment(assignment::Params),
}

/// The mean-shift baseline's settings (`[mean_shift]`).
pub mod mean_shift {
    /// The mean-shift law's gains (`[mean_shift]`) and what it needs of the
    /// robot's body; `Default` gives the authors' values and our robot's.
    #[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    pub struct Params {
        /// κ of shape-entering, m/s at ξ = 1 (`Fcn_CalEnteringCmd.m`: 10).
        pub enter_gain: f64,
        /// κ_1 towards the mean of the sensed black cells, s⁻¹ (5).
        pub fill_gain: f64,
        /// κ_2 towards the mean of the unoccupied ones, s⁻¹ (15).
        pub explore_gain: f64,
        /// κ_1 of repulsion, m/s per unit of (r_avoid − d)/d (25).
        pub avoid_gain: f64,
        /// κ_2 of velocity consensus (1).
        pub consensus_gain: f64,
        /// k_v, how fast the velocity follows its command, s⁻¹ (`UpdateRobotMotion`:
        /// 0.1 per 0.01 s step = 10).
        pub velocity_gain: f64,
        /// The body's radius (`[robot] r_body`): a neighbour occupies at least
        /// 2 r_body around it.
        pub r_body: f64,
        /// The command's speed limit (`[robot] max_speed`; the authors' v_max).
        pub max_speed: f64,
    }

    impl Default for Params {
        fn default() -> Params {
            Params {
                enter_gain: 10.0,
                fill_gain: 5.0,
                explore_gain: 15.0,
                avoid_gain: 25.0,
                consensus_gain: 1.0,
                velocity_gain: 10.0,
                r_body: 0.2,
                max_speed: 3.0,
            }
        }
    }
}

/// The identity-based baseline's settings (`[assignment]`).
pub mod assignment {
    /// The most robots the planner plans for: the Hungarian method is O(n³).
    pub const MAX_PLANNED: usize = 2000;

    /// When the planner plans again (`[assignment] reassign`).
    #[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
    pub enum Reassign {
        /// Never: one plan before the first tick. A dead robot's goal stays
        /// empty; a robot that joins gets none.
        #[default]
        Never,
        /// Once a change of membership is detected (`detect_s` after it): over
        /// the robots alive then.
        OnDetect,
    }

    /// The assignment baseline's settings (`[assignment]`): the robot's gains
    /// and what it needs of its body, and the planner's policy (which the robot
    /// does not read). `Default` gives the documented defaults.
    #[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    pub struct Params {
        /// k_p, s⁻² (`position_gain`, 4).
        pub position_gain: f64,
        /// k_d, s⁻¹ (`damping_gain`, 4: critically damped with k_p = 4).
        pub damping_gain: f64,
        /// The velocity command's speed limit (`[robot] max_speed`), m/s.
        pub max_speed: f64,
        /// The planner's policy (`reassign`, default never).
        pub reassign: Reassign,
        /// How long after a change of membership the planner knows of it
        /// (`detect_s`, a heartbeat timeout, 0.5 s), simulated seconds.
        pub detect_s: f64,
    }

    /// The default `position_gain`, `damping_gain` and `detect_s`.
    pub const POSITION_GAIN: f64 = 4.0;
    pub const DAMPING_GAIN: f64 = 4.0;
    pub const DETECT_S: f64 = 0.5;

    impl Default for Params {
        fn default() -> Params {
            Params {
                position_gain: POSITION_GAIN,
                damping_gain: DAMPING_GAIN,
                max_speed: 3.0,
                reassign: Reassign::Never,
                detect_s: DETECT_S,
            }
        }
    }
}
