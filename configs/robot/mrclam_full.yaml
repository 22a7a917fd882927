# Scale on real data: MRCLAM Dataset 1, robot 1's whole log (every landmark sighting: 4771 sightings, 3517
# poses, 15 landmarks, 10551 path coordinates).  Above 3000 path coordinates the sampler's draw is `block_moves`
# preconditioned Crank-Nicolson moves around the Laplace approximation at the MAP (Cholesky of the full
# Hessian); a single-site sweep would cost O(T K) per draw.  Target: PSRF < 1.2 in under 10 minutes on 2 cores.
data:
  mrclam: {path: ../shared/data/mrclam/MRCLAM_Dataset1, robot: 1}
algorithm: {chunk_draws: 100}
baselines: {ekf: true, rbpf: {particles: [1000], proposal: motion}, map: true, gtsam: true}
targets: {psrf_max: 1.2}
