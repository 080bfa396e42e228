//! A 10 Hz control loop against a running `planner-service`, as an autonomy stack embeds it.
//!
//! ```text
//! planner-service --name demo &
//! cargo run --release -p client --example embed -- demo [SECONDS]
//! ```
//!
//! The world is a straight two-lane road with a slower car ahead in the ego's lane, predicted at
//! constant speed. Every 100 ms the loop fills a request in shared memory with the current ego
//! state and the car's prediction, asks for a plan within 20 ms, and moves the ego along the
//! plan by one cycle (a perfect tracker stands in for the controller). When the service is not
//! there or dies, the loop keeps its last plan and tries again next cycle, as a stack must.

use std::thread;
use std::time::{Duration, Instant};

use client::{ClientError, PlannerClient};
use ipc_types::{
    EgoState, Lane, NO_LANE, Obstacle, ObstacleClass, PREDICTION_DT, Plan, PredictedState, PredictionMode, SpeedZone,
};

const CYCLE: Duration = Duration::from_millis(100);
const BUDGET: Duration = Duration::from_millis(20);
const LANE_WIDTH: f64 = 3.7;

fn main() {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "demo".to_string());
    let seconds: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(10.0);
    if let Err(e) = run(&name, seconds) {
        eprintln!("embed: {e}");
        std::process::exit(2);
    }
}

fn lane(y: f64, left: u8, right: u8) -> Result<Lane, ClientError> {
    let mut lane = Lane { width: LANE_WIDTH, left, right, on_route: 1, ..Lane::default() };
    for i in 0..=100 {
        lane.centre
            .push(ipc_types::Point2 { x: -50.0 + 10.0 * f64::from(i), y })
            .map_err(|source| ClientError::Capacity { what: "lane points", source })?;
    }
    lane.speed_zones
        .push(SpeedZone { s_start: 0.0, limit: 25.0 })
        .map_err(|source| ClientError::Capacity { what: "speed zones", source })?;
    lane.change_left_permitted = u8::from(left != NO_LANE);
    lane.change_right_permitted = u8::from(right != NO_LANE);
    Ok(lane)
}

/// A car at `x` in the right lane at `v`, predicted at constant speed for 5 s.
fn slow_car(x: f64, v: f64) -> Result<Obstacle, ClientError> {
    let mut mode = PredictionMode { probability: 1.0, ..PredictionMode::default() };
    for k in 0..=50 {
        let t = k as f64 * PREDICTION_DT;
        mode.states
            .push(PredictedState { x: x + v * t, y: 0.0, theta: 0.0, v })
            .map_err(|source| ClientError::Capacity { what: "prediction states", source })?;
    }
    let mut car =
        Obstacle { id: 7, class: ObstacleClass::Vehicle.code(), length: 4.6, width: 1.9, ..Obstacle::default() };
    car.modes.push(mode).map_err(|source| ClientError::Capacity { what: "modes", source })?;
    Ok(car)
}

/// Where the plan has the ego `dt` seconds after its start (plan states are 0.1 s apart).
fn advance(plan: &Plan, dt: f64) -> Option<EgoState> {
    let states = plan.trajectory.as_slice();
    let k = (dt / PREDICTION_DT).round() as usize;
    states.get(k).or(states.last()).copied()
}

fn run(name: &str, seconds: f64) -> Result<(), ClientError> {
    // Lane 0 is the right lane (y = 0), lane 1 its left neighbour.
    let lanes = [lane(0.0, 1, NO_LANE)?, lane(LANE_WIDTH, NO_LANE, 0)?];
    let mut ego = EgoState { v: 20.0, ..EgoState::default() };
    let mut car_x = 40.0;
    let car_v = 12.0;
    let mut client: Option<PlannerClient> = None;
    let start = Instant::now();
    let mut next = start;
    let mut cycle = 0u64;
    let mut worst = Duration::ZERO;
    while start.elapsed().as_secs_f64() < seconds {
        next += CYCLE;
        cycle += 1;
        let lane_now = if ego.y > LANE_WIDTH / 2.0 { 1 } else { 0 };
        let asked = Instant::now();
        let answer = (|| {
            let c = match &client {
                Some(c) => c,
                None => client.insert(PlannerClient::connect(name)?),
            };
            let mut request = c.request()?;
            request.ego(ego, (4.5, 1.8), lane_now).ids(cycle, 1);
            for l in &lanes {
                request.lane(l)?;
            }
            request.obstacle(&slow_car(car_x, car_v)?)?;
            request.plan(BUDGET)
        })();
        let took = asked.elapsed();
        worst = worst.max(took);
        match answer {
            Ok(a) => {
                let plan = a.plan();
                println!(
                    "t {:5.1} s  x {:7.1} y {:5.2} v {:5.2} m/s | {:<12} cost {:8.2} weights v{} | {:6.2} ms{}",
                    start.elapsed().as_secs_f64(),
                    ego.x,
                    ego.y,
                    ego.v,
                    plan.behaviour().map(|b| b.name()).unwrap_or("?"),
                    plan.total_cost,
                    plan.weights_version,
                    took.as_secs_f64() * 1e3,
                    if plan.cut != 0 { " (budget cut work)" } else { "" },
                );
                if let Some(s) = advance(plan, CYCLE.as_secs_f64()) {
                    ego = s;
                }
            }
            Err(e) => {
                // Keep driving the last plan's state forward; reconnect next cycle.
                println!("t {:5.1} s  no plan: {e}", start.elapsed().as_secs_f64());
                if matches!(e, ClientError::ServiceGone(_) | ClientError::Connect(_)) {
                    client = None;
                }
            }
        }
        car_x += car_v * CYCLE.as_secs_f64();
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            thread::sleep(wait);
        }
    }
    println!(
        "{cycle} cycles, slowest round trip {:.2} ms (budget {} ms)",
        worst.as_secs_f64() * 1e3,
        BUDGET.as_millis()
    );
    Ok(())
}
