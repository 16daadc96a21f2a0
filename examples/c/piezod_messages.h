/*
 * piezod's iceoryx2 payloads for C and C++ tools: the structs of
 * daemon/protocol/src/messages.rs, layout version 3, field for field.
 * `cargo test -p protocol --test c_header` compiles this header and checks
 * every size and offset against the Rust definitions.
 *
 * Services of a daemon instance I: "piezod/I/telemetry" (publish-subscribe,
 * piezod_telemetry_batch), "piezod/I/status" (publish-subscribe,
 * piezod_status, history 1), "piezod/I/command" (request-response,
 * piezod_command -> piezod_command_reply), "piezod/I/record" (publish-subscribe,
 * piezod_record_batch: the data recorder's rows). Open them, never create them:
 * the daemon creates them with the settings it needs. The iceoryx2 type name
 * of each payload is the PIEZOD_*_TYPE_NAME beside it. Shared memory belongs
 * to the daemon's user (mode 0600): run the tool as that user.
 */
#ifndef PIEZOD_MESSAGES_H
#define PIEZOD_MESSAGES_H

#include <stdint.h>

#define PIEZOD_VERSION 3u
#define PIEZOD_BATCH_SAMPLES 64
#define PIEZOD_TEXT_BYTES 128
#define PIEZOD_COMMAND_DATA 4096
#define PIEZOD_RECORD_SIGNALS 32
#define PIEZOD_RECORD_ROWS 64

/* TelemetrySample.flags */
#define PIEZOD_FLAG_RC_ACTIVE 1u
#define PIEZOD_FLAG_RC_TRIPPED 2u
#define PIEZOD_FLAG_DELAY_CLAMPED 4u
#define PIEZOD_FLAG_LEARNING_STAGED 8u
#define PIEZOD_FLAG_IIC_IDENTIFYING 16u
#define PIEZOD_FLAG_IIC_MEASURING 32u
#define PIEZOD_FLAG_IIC_LEARNING_OFF 64u
#define PIEZOD_FLAG_AT_TRAVEL_LIMIT 128u
#define PIEZOD_FLAG_OUTPUT_SATURATED 256u
#define PIEZOD_FLAG_INPUTS_HELD 512u
#define PIEZOD_FLAG_ON_TARGET_X 1024u
#define PIEZOD_FLAG_ON_TARGET_Y 2048u
#define PIEZOD_FLAG_ON_TARGET_Z 4096u

/* TelemetrySample.lines: a raster wave's scan clocks */
#define PIEZOD_LINE_PIXEL_CLOCK 1u
#define PIEZOD_LINE_LINE_CLOCK 2u
#define PIEZOD_LINE_FRAME_CLOCK 4u

/* Command.kind (arguments: see daemon/protocol/src/request.rs) */
#define PIEZOD_CMD_FEEDBACK_GAIN 1u
#define PIEZOD_CMD_REPETITIVE 2u
#define PIEZOD_CMD_DELAY_RANGE 3u
#define PIEZOD_CMD_VELOCITY 4u
#define PIEZOD_CMD_CLEAR_FAULT 5u
#define PIEZOD_CMD_Q_FILTER 6u
#define PIEZOD_CMD_LEARNING_FILTER 7u
#define PIEZOD_CMD_IIC_LEARNING 8u
#define PIEZOD_CMD_IIC_RESET 9u
#define PIEZOD_CMD_IIC_RHO 10u
#define PIEZOD_CMD_IIC_PHI 11u
#define PIEZOD_CMD_TRIANGLE 12u
#define PIEZOD_CMD_TRIAL 13u
#define PIEZOD_CMD_SETPOINT 14u
#define PIEZOD_CMD_BLACKBOX_SAVE 15u
#define PIEZOD_CMD_RECORD_START 16u
#define PIEZOD_CMD_RECORD_STOP 17u
#define PIEZOD_CMD_RECORD_TRIGGER 18u
#define PIEZOD_CMD_ON_TARGET 19u
#define PIEZOD_CMD_WAVE_LOAD 20u /* args: part, parts, token; data: the wave crate's wire form */
#define PIEZOD_CMD_WAVE_START 21u
#define PIEZOD_CMD_WAVE_STOP 22u
#define PIEZOD_CMD_WAVE_SHOW 23u
#define PIEZOD_CMD_TRIGGER_DISTANCE 24u /* args: start, step, stop (nm), width (s); data: line[, measured, rising]; data [line] alone: the line's trigger off */
#define PIEZOD_CMD_TRIGGER_BAND 25u /* args: min, max (nm); data: line, measured, inside */
#define PIEZOD_CMD_TRIGGER_ON_TARGET 26u /* data: line */

/* CommandReply.code */
#define PIEZOD_REJECT_VERSION 1u
#define PIEZOD_REJECT_UNKNOWN 2u
#define PIEZOD_REJECT_NOT_FINITE 3u
#define PIEZOD_REJECT_OUT_OF_RANGE 4u
#define PIEZOD_REJECT_UNSTABLE 5u
#define PIEZOD_REJECT_CRITERION 6u
#define PIEZOD_REJECT_NOT_APPLICABLE 7u
#define PIEZOD_REJECT_BUSY 8u
#define PIEZOD_REJECT_LENGTH 9u
#define PIEZOD_REJECT_DENIED 10u

/* Status.state */
#define PIEZOD_STATE_UNCONFIGURED 0u
#define PIEZOD_STATE_INACTIVE 1u
#define PIEZOD_STATE_ACTIVE 2u
#define PIEZOD_STATE_FAULT 3u
#define PIEZOD_STATE_STOPPING 4u

/* Status.iic_state */
#define PIEZOD_LEARNER_IDENTIFYING 0u
#define PIEZOD_LEARNER_LEARNING 1u
#define PIEZOD_LEARNER_OFF 2u
#define PIEZOD_LEARNER_HALTED 3u
#define PIEZOD_LEARNER_STALLED 4u
#define PIEZOD_LEARNER_WAITING 5u

/* Command.axis */
#define PIEZOD_AXIS_X 0u
#define PIEZOD_AXIS_Y 1u
#define PIEZOD_AXIS_Z 2u

/* A three-axis nanopositioner's y or z in a telemetry sample. */
#define PIEZOD_AXIS_SAMPLE_TYPE_NAME "piezod::AxisSample::v3"
typedef struct {
    double r_nm;
    double y_nm;
    double e_nm;
    double feedforward_v;
} piezod_axis_sample;

#define PIEZOD_TELEMETRY_SAMPLE_TYPE_NAME "piezod::TelemetrySample::v4"
typedef struct {
    uint64_t k;
    int64_t t_ns;
    double r_nm;
    double y_nm;
    double e_nm;
    double w_nm;
    double u_hz;
    double alpha_rad;
    double capacitive_nm;
    double volts[4];
    uint32_t delay_samples;
    uint32_t flags;
    uint32_t lines;    /* digital outputs the device took: PIEZOD_LINE_* */
    uint32_t reserved; /* zero */
    double feedforward_v;
    uint64_t trial;
    piezod_axis_sample more_axes[2]; /* y, z; zero with one axis */
} piezod_telemetry_sample;

#define PIEZOD_TELEMETRY_BATCH_TYPE_NAME "piezod::TelemetryBatch::v4"
typedef struct {
    uint32_t version;
    uint32_t count;
    uint64_t sequence;
    uint64_t dropped_before;
    int64_t realtime_ns;
    piezod_telemetry_sample samples[PIEZOD_BATCH_SAMPLES];
} piezod_telemetry_batch;

#define PIEZOD_STATUS_TYPE_NAME "piezod::Status::v3"
typedef struct {
    uint32_t version;
    uint32_t state;
    uint64_t sequence;
    uint64_t cycles;
    uint64_t overruns;
    uint64_t telemetry_dropped;
    uint64_t telemetry_batches;
    uint64_t subscribers;
    uint64_t subscriber_lost_batches;
    double rms_error_nm;
    uint32_t delay_min;
    uint32_t delay_max;
    double wake_p99_us;
    double wake_max_us;
    double exec_max_us;
    uint32_t iic_state;
    uint32_t axes;
    uint32_t stage; /* 0 walking piezo, 1 nanopositioner */
    uint32_t on_target; /* bit i: axis i (x, y, z) on target */
    uint64_t iic_iteration;
    double iic_trial_rms_nm;
    uint64_t iic_trial_samples;
    uint32_t more_axes_iic_state[2];
    double more_axes_trial_rms_nm[2];
    uint8_t fault[PIEZOD_TEXT_BYTES];
} piezod_status;

#define PIEZOD_COMMAND_TYPE_NAME "piezod::Command::v3"
typedef struct {
    uint32_t version;
    uint32_t kind;
    uint32_t len;
    uint32_t axis;
    double args[4];
    double data[PIEZOD_COMMAND_DATA];
} piezod_command;

#define PIEZOD_COMMAND_REPLY_TYPE_NAME "piezod::CommandReply::v3"
typedef struct {
    uint32_t version;
    uint32_t accepted;
    uint32_t code;
    uint32_t value;
    uint8_t text[PIEZOD_TEXT_BYTES];
} piezod_command_reply;

#define PIEZOD_RECORD_BATCH_TYPE_NAME "piezod::RecordBatch::v3"
typedef struct {
    uint32_t version;
    uint32_t session;
    uint64_t sequence;
    uint32_t count;
    uint32_t signals;
    uint64_t dropped_before;
    uint64_t trigger_k; /* UINT64_MAX before the trigger */
    uint32_t ended;
    uint32_t reserved;
    int64_t realtime_ns;
    int64_t monotonic_ns;
    int64_t period_ns;
    uint64_t k[PIEZOD_RECORD_ROWS];
    int64_t t_ns[PIEZOD_RECORD_ROWS];
    double values[PIEZOD_RECORD_ROWS][PIEZOD_RECORD_SIGNALS];
} piezod_record_batch;

#endif /* PIEZOD_MESSAGES_H */
