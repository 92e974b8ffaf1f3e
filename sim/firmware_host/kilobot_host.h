/*
 * The twin's side of a Kilobot program built for the host: every robot's
 * kilolib state in per-robot arrays, and one call that runs all of them.
 *
 * A program keeps its state in one struct it reaches through a pointer (see
 * firmware/phototaxis.h); a small glue file tells the host runtime the size of
 * that struct and how to point the program at one robot's copy of it.
 */
#ifndef KILOBOT_HOST_H
#define KILOBOT_HOST_H

#include <stddef.h>
#include <stdint.h>

#define KB_EXPORT __attribute__((visibility("default")))

/* kilolib's run states, as the overhead controller's messages set them. */
enum {
    KB_SLEEPING = 0,
    KB_IDLE = 1,
    KB_BATTERY = 2,
    KB_RUNNING = 3,
    KB_CHARGING = 4,
    KB_BOOTLOADER = 5
};

/* Per-robot arrays, each of `n` entries (or n * width), owned by the caller. */
typedef struct {
    int32_t n;
    uint8_t *state;      /* n * kb_state_size(): the program's own state */
    uint32_t *ticks;     /* kilo_ticks */
    int64_t *tick_no;    /* clock ticks so far: the next one is at phase + tick_no * tick_s */
    double *phase;       /* s: time of the robot's first clock tick */
    uint16_t *uid;       /* kilo_uid */
    uint8_t *calib;      /* n * 4: kilo_turn_left, kilo_turn_right, kilo_straight_left, kilo_straight_right */
    uint8_t *mode;       /* KB_SLEEPING ... KB_BOOTLOADER */
    uint8_t *fresh;      /* 1: the program was just started, loop() runs without waiting for a tick */
    uint8_t *duty;       /* n * 2: the motor duty-cycle registers (left, right) */
    uint8_t *motors_on;  /* kilolib's motor enable: off outside RUNNING */
    uint8_t *out;        /* n * 2: what the motors get: duty while enabled, else 0 */
    uint8_t *color;      /* the LED, RGB() bits */
    int16_t *light;      /* get_ambientlight() for this step, 0..1023 (-1: ADC busy) */
    int16_t *voltage;    /* get_voltage(), 0..1023 */
    uint32_t *spinups;   /* spinup_motors() calls so far */
    uint32_t *loops;     /* loop() calls so far */
    double *turn;        /* out: +1 the robot pivots left (left motor only), else -1 */
} kb_swarm_t;

/* Provided by the program's glue file. */
size_t kb_program_state_size(void);
void kb_program_select(void *state);

KB_EXPORT size_t kb_state_size(void);
/* Power-on or reset of robots [i0, i1): registers cleared, kilo_ticks = 0,
 * setup() run, kilolib IDLE (the program waits for RUN). */
KB_EXPORT void kb_boot(kb_swarm_t *s, int32_t i0, int32_t i1);
/* The program restarted on every robot with its clock where it is (the
 * robots put down and reset, then RUN): setup() and at once loop(). */
KB_EXPORT void kb_restart(kb_swarm_t *s);
/* A message from the overhead controller heard by every robot. */
KB_EXPORT void kb_message(kb_swarm_t *s, uint8_t type);
/* How many robots have a clock tick due by time t (s), or a loop() pending. */
KB_EXPORT int32_t kb_due(const kb_swarm_t *s, double t, double tick_s);
/* Run every robot's clock ticks up to time t (s), loop() on each tick while
 * the program runs; then fill `out` with what each robot's motors get and
 * `turn` with its pivot. Returns how many robots do not pivot (both motors
 * or neither). */
KB_EXPORT int32_t kb_step(kb_swarm_t *s, double t, double tick_s);

#endif /* KILOBOT_HOST_H */
