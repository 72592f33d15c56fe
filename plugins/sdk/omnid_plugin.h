/* omnid plugin ABI: the C contract between omnid-server and expert / gate plugins.
 *
 * A plugin is a shared library that exports exactly one symbol, `omnid_plugin_entry`, returning a
 * static table (omnid_plugin) that names the ABI version it was built against and the plugin's
 * kind. Nothing but C types crosses this boundary. Every call returns an omnid_status; on failure
 * the plugin writes a NUL-terminated message into the caller's buffer (omnid_error) and never
 * throws, aborts or exits.
 *
 * Versioning: OMNID_ABI_MAJOR changes on a break, OMNID_ABI_MINOR grows when fields are appended.
 * The server refuses a plugin whose major differs from its own or whose minor is newer, and reads
 * the fields a minor version appended only from plugins built with that minor or a later one.
 *
 * Retries: when a batched call fails, the server calls the plugin again with each row alone, so
 * that one bad row fails only its own request. A call may therefore see the same row twice; a
 * plugin that keeps per-robot state (keyed by robot_ids / episode_ids) must make a repeated row
 * harmless, e.g. by updating its state only from calls that succeed.
 *
 * Tensors are batch-first and row-major. Ownership: everything passed *into* a plugin call is owned
 * by the server and valid only during that call; everything a plugin returns through a describe
 * call is owned by the plugin and valid until its destroy.
 */
#ifndef OMNID_PLUGIN_H_
#define OMNID_PLUGIN_H_

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define OMNID_ABI_MAJOR 1
#define OMNID_ABI_MINOR 4

#define OMNID_ENTRY_SYMBOL "omnid_plugin_entry"

#if defined(__GNUC__)
#define OMNID_EXPORT __attribute__((visibility("default")))
#else
#define OMNID_EXPORT
#endif

typedef enum omnid_status {
  OMNID_OK = 0,
  OMNID_ERR_INVALID_ARGUMENT = 1, /* the input was not what the plugin declared */
  OMNID_ERR_INTERNAL = 2,         /* anything else; the request fails, the server goes on */
  OMNID_ERR_UNSUPPORTED = 3       /* an optional call or an option the plugin does not offer */
} omnid_status;

/* A caller-owned message buffer. Plugins write at most `capacity` bytes including the NUL. */
typedef struct omnid_error {
  char* message;
  size_t capacity;
} omnid_error;

typedef enum omnid_plugin_kind { OMNID_PLUGIN_EXPERT = 1, OMNID_PLUGIN_GATE = 2 } omnid_plugin_kind;

typedef enum omnid_dtype { OMNID_DTYPE_F32 = 1, OMNID_DTYPE_U8 = 2 } omnid_dtype;

/* What a DDPM-family model's output means (omnid_schedule.prediction_type); the server's DDPM/DDIM
 * samplers convert between the first three. The last two are kept for ABI 1.0 compatibility; ABI
 * 1.1 experts of other families say so in omnid_expert_info.family instead. */
typedef enum omnid_prediction_type {
  OMNID_PREDICT_EPSILON = 1,
  OMNID_PREDICT_SAMPLE = 2,
  OMNID_PREDICT_V = 3,
  OMNID_PREDICT_FLOW_VELOCITY = 4,
  OMNID_PREDICT_CONSISTENCY = 5
} omnid_prediction_type;

typedef enum omnid_beta_schedule {
  OMNID_BETA_LINEAR = 1,
  OMNID_BETA_SCALED_LINEAR = 2,
  OMNID_BETA_SQUAREDCOS_CAP_V2 = 3
} omnid_beta_schedule;

/* The schedule an expert was trained with. Experts of one policy must agree on all of it. */
typedef struct omnid_schedule {
  int32_t num_train_timesteps; /* 100 in Diffusion Policy's configs */
  int32_t beta_schedule;       /* omnid_beta_schedule */
  float beta_start;            /* linear / scaled_linear only */
  float beta_end;
  int32_t prediction_type; /* omnid_prediction_type */
  int32_t clip_sample;     /* bool */
  float clip_sample_range; /* 1.0 in the reference configs */
} omnid_schedule;

/* ABI 1.1: the model family, which fixes what predict / predict_level return and which noise
 * level they take. Experts of one policy are composed in the quantity their family shares at one
 * noise level (docs/design.md, "Families"):
 *   DDPM         predict(x_t, t): epsilon, sample or v at integer train timestep t (omnid_schedule)
 *   EDM          predict_level(x, sigma): the denoised estimate D(x, sigma), x = x0 + sigma n
 *   CONSISTENCY  predict_level(x, sigma): the consistency function f(x, sigma), an estimate of x0
 *   FLOW         predict_level(x, t): the velocity v = dx/dt of x_t = (1 - t) x0 + t n, t in [0, 1]
 */
typedef enum omnid_family {
  OMNID_FAMILY_DDPM = 0,
  OMNID_FAMILY_EDM = 1,
  OMNID_FAMILY_CONSISTENCY = 2,
  OMNID_FAMILY_FLOW = 3
} omnid_family;

/* ABI 1.1: the noise levels an EDM or consistency expert was trained on (Karras et al. 2022). */
typedef struct omnid_noise_levels {
  float sigma_min;
  float sigma_max;
  float sigma_data;
  float rho; /* the sampler's default Karras spacing */
} omnid_noise_levels;

/* One input an expert or gate needs, prepared by the server from each observation. */
typedef enum omnid_input_kind {
  OMNID_INPUT_RGB = 1,        /* u8 [B, T, H, W, 3] for `camera`, resized to height x width */
  OMNID_INPUT_DEPTH = 2,      /* f32 [B, T, H, W] metres, 0 = no return, resized (nearest) */
  OMNID_INPUT_POINTCLOUD = 3, /* f32 [B, T, num_points, 3] world frame, from the depth of
                                 `camera` (a comma-separated list of cameras), cropped to
                                 [bounds_min, bounds_max] and subsampled to num_points */
  OMNID_INPUT_PROPRIO = 4,    /* f32 [B, T, length], raw robot units */
  OMNID_INPUT_CAMERA = 5,     /* f32 [B, T, 20] for `camera`: fx fy cx cy (for the resized image)
                                 then the 4x4 world-from-camera extrinsics, row-major */
  OMNID_INPUT_EXTRA = 6,      /* f32 [B, T, length], the request's extra tensor `name` */
  OMNID_INPUT_MASK = 7        /* ABI 1.3: u8 [B, T, H, W] semantic labels of `camera` (0 =
                                 background), resized (nearest) to height x width */
} omnid_input_kind;

typedef struct omnid_input_spec {
  int32_t kind;       /* omnid_input_kind */
  const char* name;   /* unique within the plugin; for EXTRA the request's tensor name */
  const char* camera; /* RGB, DEPTH, MASK, CAMERA: one camera; POINTCLOUD: comma-separated */
  int32_t height;     /* RGB, DEPTH, MASK, CAMERA: the image size the plugin wants */
  int32_t width;
  int32_t length;     /* PROPRIO, EXTRA: values per step */
  int32_t num_points; /* POINTCLOUD */
  float bounds_min[3];
  float bounds_max[3];
} omnid_input_spec;

/* A tensor passed into a plugin: `data` points at prod(shape) elements of `dtype`. */
typedef struct omnid_tensor {
  const char* name; /* the input spec's name */
  int32_t dtype;    /* omnid_dtype */
  int32_t ndim;
  int64_t shape[6];
  const void* data;
} omnid_tensor;

/* A batch of observation histories, one tensor per declared input, in declaration order.
 * Rows are requests; T is the plugin's n_obs_steps (gates: the policy's). */
typedef struct omnid_observation_batch {
  int64_t batch;
  int32_t n_steps;
  int32_t n_inputs;
  const omnid_tensor* inputs;
  const char* const* robot_ids;   /* [batch], "" when the client gave none */
  const char* const* episode_ids; /* [batch] */
} omnid_observation_batch;

typedef struct omnid_expert_info {
  const char* modality; /* "state", "rgb", "depth", "pointcloud", "bev", ... */
  int32_t action_dim;
  int32_t horizon;
  int32_t n_obs_steps;
  int32_t n_action_steps;
  float dt;         /* seconds between actions */
  int32_t cond_dim; /* size of one condition vector */
  omnid_schedule schedule;
  /* Action normalization: x_norm = 2 (x - min) / (max - min) - 1 per action element, and
   * x_norm = x - min where max - min < 1e-4 (a constant dimension, as Diffusion Policy's
   * normalizer does). NULL means the expert works in robot units. The server un-normalizes the
   * composed chunk with these. */
  const float* action_min;
  const float* action_max;
  int32_t n_inputs;
  const omnid_input_spec* inputs;
  /* ---- ABI 1.1 (zero from 1.0 plugins: DDPM, no per-frame encoding) ---- */
  int32_t family;           /* omnid_family */
  omnid_noise_levels noise; /* EDM, CONSISTENCY */
  /* > 0 when encode works per frame (each observation step encoded alone, then combined):
   * the size of one frame's features; the expert then offers encode_frame and combine_frames. */
  int32_t frame_dim;
} omnid_expert_info;

/* Creation arguments for both kinds. */
typedef struct omnid_create_args {
  const char* config_path; /* the plugin's yaml file (expert.yaml, gate.yaml) */
  const char* model_dir;   /* the folder holding it and its weights */
  /* Gates only: the policy's experts, in order; each expert's cond_dim. */
  int32_t n_experts;
  const char* const* expert_names;
  const char* const* expert_modalities;
  const int32_t* expert_cond_dims;
  int32_t n_obs_steps; /* gates: the policy's */
  /* ---- ABI 1.2 ---- */
  /* The bound on per-robot state a plugin keeps (keyed by robot_ids): at most this many robots
   * (server.yaml limits.max_sessions), each forgotten after robot_state_idle_s seconds unseen
   * (limits.session_idle_s). 0: the plugin's own bound. */
  int64_t max_robot_states;
  double robot_state_idle_s;
} omnid_create_args;

/* ---- expert ---------------------------------------------------------------------------------- */
typedef struct omnid_expert_api {
  /* Required. Builds an expert from args->config_path; on failure returns non-OK and a message. */
  omnid_status (*create)(const omnid_create_args* args, void** out_expert, omnid_error* err);
  /* Required. Fills *out; pointers stay valid until destroy. */
  omnid_status (*describe)(void* expert, omnid_expert_info* out, omnid_error* err);
  /* Required. Turns each row's observation history into a condition vector:
   * out_cond is [obs->batch, cond_dim] f32. */
  omnid_status (*encode)(void* expert, const omnid_observation_batch* obs, float* out_cond,
                         omnid_error* err);
  /* Required. Model output for each row: x_t and out are [batch, horizon, action_dim] f32 in the
   * normalized action space, t is [batch] integer train timesteps, cond is [batch, cond_dim]. Rows
   * are independent: a row's result must not depend on the other rows of the batch. */
  omnid_status (*predict)(void* expert, int64_t batch, const float* x_t, const int64_t* t,
                          const float* cond, float* out, omnid_error* err);
  /* Required. Frees everything the expert owns. */
  void (*destroy)(void* expert);
  /* ---- ABI 1.1, each optional (NULL: not offered) ---- */
  /* Required for the EDM, CONSISTENCY and FLOW families: the model output at continuous noise
   * levels, level[b] = sigma (EDM, CONSISTENCY) or t (FLOW); shapes as predict. */
  omnid_status (*predict_level)(void* expert, int64_t batch, const float* x, const float* level,
                                const float* cond, float* out, omnid_error* err);
  /* With frame_dim > 0: one frame's features per row. obs has n_steps 1 (tensors [B, 1, ...]);
   * out_frames is [obs->batch, frame_dim]. A frame's features depend on that frame alone. */
  omnid_status (*encode_frame)(void* expert, const omnid_observation_batch* obs, float* out_frames,
                               omnid_error* err);
  /* With frame_dim > 0: the condition from n_obs_steps frames' features, oldest first:
   * frames is [batch, n_obs_steps, frame_dim], out_cond [batch, cond_dim]. combine_frames of
   * encode_frame's outputs equals encode of the same history. */
  omnid_status (*combine_frames)(void* expert, int64_t batch, const float* frames, float* out_cond,
                                 omnid_error* err);

  /* ---- ABI 1.4, optional (NULL: not offered) ---- */
  /* The vector-Jacobian product of the model output with respect to its noisy input, for guided
   * real-time chunking (docs/realtime.md): out_grad[b] = cotangent[b]^T d out(x[b]) / d x[b], with
   * out as predict (DDPM: level[b] is the integer train timestep t as a float) or predict_level
   * returns it at the same x, level and cond. x, cotangent and out_grad are [batch, horizon,
   * action_dim]; the condition is held fixed. Rows are independent, as for predict. */
  omnid_status (*vjp)(void* expert, int64_t batch, const float* x, const float* level,
                      const float* cond, const float* cotangent, float* out_grad, omnid_error* err);
} omnid_expert_api;

/* ---- gate ------------------------------------------------------------------------------------ */
/* Per-robot state a plugin keeps, for the server's /metrics (omnid_state_evictions_total). */
typedef struct omnid_state_stats {
  int64_t entries;     /* held now */
  int64_t evicted_lru; /* since create: dropped to stay within the bound */
  int64_t evicted_ttl; /* since create: dropped for being idle */
} omnid_state_stats;

typedef struct omnid_gate_info {
  int32_t n_inputs;
  const omnid_input_spec* inputs; /* observation inputs the gate reads (may be 0) */
  int32_t needs_conditions;       /* bool: pass the experts' condition vectors */
} omnid_gate_info;

typedef struct omnid_gate_api {
  /* Required. args carries the policy's experts. */
  omnid_status (*create)(const omnid_create_args* args, void** out_gate, omnid_error* err);
  /* Required. */
  omnid_status (*describe)(void* gate, omnid_gate_info* out, omnid_error* err);
  /* Required. out_weights is [obs->batch, n_experts] f32, non-negative; the server renormalizes.
   * conds[i] is expert i's [batch, cond_dim_i] conditions, or NULL when needs_conditions is 0 or
   * expert i was dropped for this batch (its modality is missing). */
  omnid_status (*weights)(void* gate, const omnid_observation_batch* obs, const float* const* conds,
                          float* out_weights, omnid_error* err);
  /* Required. */
  void (*destroy)(void* gate);
  /* ---- ABI 1.2, optional (NULL: the gate keeps no per-robot state) ---- */
  omnid_status (*state_stats)(void* gate, omnid_state_stats* out, omnid_error* err);
} omnid_gate_api;

/* ---- the entry table ------------------------------------------------------------------------- */
typedef struct omnid_plugin {
  uint32_t abi_major; /* OMNID_ABI_MAJOR the plugin was built with */
  uint32_t abi_minor; /* OMNID_ABI_MINOR the plugin was built with */
  int32_t kind;       /* omnid_plugin_kind */
  const char* name;   /* e.g. "gaussian" */
  const char* version;
  /* Non-zero if encode/predict/weights may be called from several threads at once on one
   * instance. Otherwise the server serializes calls per instance. */
  int32_t thread_safe;
  const omnid_expert_api* expert; /* kind == OMNID_PLUGIN_EXPERT */
  const omnid_gate_api* gate;     /* kind == OMNID_PLUGIN_GATE */
} omnid_plugin;

typedef const omnid_plugin* (*omnid_plugin_entry_fn)(void);

/* The one symbol a plugin exports. */
OMNID_EXPORT const omnid_plugin* omnid_plugin_entry(void);

#ifdef __cplusplus
}
#endif

#endif /* OMNID_PLUGIN_H_ */
