//! PushT on rapier2d: the world of gym-pusht (512 × 512 pixels, four walls, a kinematic circle
//! agent under PD control, a frictionless T block with mass 1, centre of gravity (0, 45) and
//! moment 3000, no momentum carried between substeps as with pymunk's damping 0), with exact
//! snapshot and restore and a batched, parallel rollout API.
//!
//! State `(agent_x, agent_y, block_x, block_y, block_angle)`; `block_*` is the body origin on the
//! bar's edge, as in gym-pusht. An action is an absolute agent target; a control step is ten
//! substeps of 0.01 s, each `v += (k_p (target − p) − k_v v) dt` for the agent, then a physics
//! step.

use rapier2d_f64::prelude::*;
use rayon::prelude::*;

pub const DT: f64 = 0.01;
pub const SUBSTEPS: usize = 10;
const K_P: f64 = 100.0;
const K_V: f64 = 20.0;

/// Everything a step reads or writes, all of it `Clone`: a clone is an exact snapshot.
#[derive(Clone)]
struct Sets {
    islands: IslandManager,
    broad_phase: DefaultBroadPhase,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
}

#[derive(Clone)]
pub struct Snapshot {
    sets: Sets,
    agent_velocity: Vector,
}

pub struct World {
    params: IntegrationParameters,
    pipeline: PhysicsPipeline,
    sets: Sets,
    agent: RigidBodyHandle,
    block: RigidBodyHandle,
    agent_velocity: Vector,
}

impl World {
    pub fn new(state: [f64; 5]) -> Self {
        let params = IntegrationParameters { dt: DT, length_unit: 100.0, max_ccd_substeps: 0, ..Default::default() };
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        for (a, b) in [
            ((5.0, 506.0), (5.0, 5.0)),
            ((5.0, 5.0), (506.0, 5.0)),
            ((506.0, 5.0), (506.0, 506.0)),
            ((5.0, 506.0), (506.0, 506.0)),
        ] {
            colliders.insert(
                ColliderBuilder::capsule_from_endpoints(Vector::new(a.0, a.1), Vector::new(b.0, b.1), 2.0)
                    .friction(0.0)
                    .build(),
            );
        }
        let agent = bodies
            .insert(RigidBodyBuilder::kinematic_velocity_based().translation(Vector::new(state[0], state[1])).build());
        colliders.insert_with_parent(ColliderBuilder::ball(15.0).friction(0.0).build(), agent, &mut bodies);
        let block = bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(state[2], state[3]))
                .rotation(state[4])
                .can_sleep(false)
                .additional_mass_properties(MassProperties::new(Vector::new(0.0, 45.0), 1.0, 3000.0))
                .build(),
        );
        for (half, centre) in [((60.0, 15.0), (0.0, 15.0)), ((15.0, 45.0), (0.0, 75.0))] {
            colliders.insert_with_parent(
                ColliderBuilder::cuboid(half.0, half.1)
                    .translation(Vector::new(centre.0, centre.1))
                    .density(0.0)
                    .friction(0.0)
                    .build(),
                block,
                &mut bodies,
            );
        }
        let sets = Sets {
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::default(),
            narrow_phase: NarrowPhase::new(),
            bodies,
            colliders,
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
        };
        Self { params, pipeline: PhysicsPipeline::new(), sets, agent, block, agent_velocity: Vector::ZERO }
    }

    pub fn snapshot(&self) -> Snapshot {
        Snapshot { sets: self.sets.clone(), agent_velocity: self.agent_velocity }
    }

    pub fn restore(&mut self, snapshot: &Snapshot) {
        self.sets = snapshot.sets.clone();
        self.agent_velocity = snapshot.agent_velocity;
    }

    fn substep(&mut self, target: Vector) {
        let position = self.sets.bodies[self.agent].translation();
        let acceleration = (target - position) * K_P - self.agent_velocity * K_V;
        self.agent_velocity += acceleration * DT;
        self.sets.bodies[self.agent].set_linvel(self.agent_velocity, true);
        let block = &mut self.sets.bodies[self.block];
        block.set_linvel(Vector::ZERO, true);
        block.set_angvel(0.0, true);
        let s = &mut self.sets;
        self.pipeline.step(
            Vector::ZERO,
            &self.params,
            &mut s.islands,
            &mut s.broad_phase,
            &mut s.narrow_phase,
            &mut s.bodies,
            &mut s.colliders,
            &mut s.impulse_joints,
            &mut s.multibody_joints,
            &mut s.soft_bodies,
            &mut s.ccd,
            &(),
            &(),
        );
    }

    /// One control step towards the absolute target.
    pub fn control(&mut self, target: [f64; 2]) {
        for _ in 0..SUBSTEPS {
            self.substep(Vector::new(target[0], target[1]));
        }
    }

    /// `(block_x, block_y, block_angle, agent_x, agent_y)`.
    pub fn observe(&self) -> [f64; 5] {
        let block = &self.sets.bodies[self.block];
        let agent = self.sets.bodies[self.agent].translation();
        let p = block.translation();
        [p.x, p.y, block.rotation().angle(), agent.x, agent.y]
    }
}

/// Roll out `actions` (`horizon × 2` targets) from `state`.
pub fn rollout(state: [f64; 5], actions: &[f64]) -> [f64; 5] {
    let mut world = World::new(state);
    for target in actions.chunks_exact(2) {
        world.control([target[0], target[1]]);
    }
    world.observe()
}

/// Outcomes for `states.len() × candidates` rollouts; `actions` is `(states, candidates,
/// horizon, 2)` in C order. Parallel over states; the same bits for any thread count.
pub fn rollouts(states: &[[f64; 5]], actions: &[f64], candidates: usize, horizon: usize) -> Vec<[f64; 5]> {
    let per_state = candidates * horizon * 2;
    assert_eq!(
        actions.len(),
        states.len() * per_state,
        "actions: shape does not match states × candidates × horizon × 2"
    );
    states
        .par_iter()
        .zip(actions.par_chunks(per_state.max(1)))
        .flat_map_iter(|(state, acts)| {
            // Build the state's world once; every candidate starts from its exact snapshot.
            let mut world = World::new(*state);
            let base = world.snapshot();
            acts.chunks(horizon * 2)
                .map(|a| {
                    world.restore(&base);
                    for target in a.chunks_exact(2) {
                        world.control([target[0], target[1]]);
                    }
                    world.observe()
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn push(state: [f64; 5], steps: usize) -> Vec<f64> {
        let centre = [state[2], state[3] + 45.0];
        (0..steps)
            .flat_map(|k| {
                let t = k as f64 / steps as f64;
                [state[0] + t * (centre[0] + 60.0 - state[0]), state[1] + t * (centre[1] - state[1])]
            })
            .collect()
    }

    #[test]
    fn requested_pose_is_the_pose_obtained() {
        let state = [100.0, 100.0, 300.0, 250.0, 0.7];
        let w = World::new(state);
        let o = w.observe();
        assert_eq!([o[0], o[1], o[3], o[4]], [300.0, 250.0, 100.0, 100.0]);
        assert!((o[2] - 0.7).abs() < 1e-15);
    }

    #[test]
    fn replay_and_snapshot_restore_are_exact() {
        let state = [150.0, 240.0, 256.0, 230.0, 0.3];
        let actions = push(state, 30);
        let a = rollout(state, &actions);
        assert_eq!(a, rollout(state, &actions));
        assert!((a[0] - state[2]).abs() + (a[1] - state[3]).abs() > 1.0, "the push should move the block: {a:?}");
        // Snapshot mid-rollout; the restored world continues exactly as the uninterrupted one.
        let mut world = World::new(state);
        for t in actions.chunks_exact(2).take(12) {
            world.control([t[0], t[1]]);
        }
        let snap = world.snapshot();
        let mut other = World::new([0.0, 0.0, 100.0, 100.0, 0.0]);
        other.restore(&snap);
        for t in actions.chunks_exact(2).skip(12) {
            world.control([t[0], t[1]]);
            other.control([t[0], t[1]]);
        }
        assert_eq!(world.observe(), a);
        assert_eq!(other.observe(), a);
    }

    #[test]
    fn batches_are_identical_for_any_thread_count() {
        let states: Vec<[f64; 5]> =
            (0..6).map(|i| [120.0 + i as f64, 200.0, 256.0, 230.0 + i as f64, 0.1 * i as f64]).collect();
        let actions: Vec<f64> = states.iter().flat_map(|s| [push(*s, 8), push(*s, 8)].concat()).collect();
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| rollouts(&states, &actions, 2, 8))
        };
        assert_eq!(run(1), run(2));
        assert_eq!(run(1)[3], rollout(states[1], &actions[2 * 16 + 16..2 * 16 + 32]));
    }
}
