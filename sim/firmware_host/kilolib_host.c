/*
 * kilolib for the host: the twin runs a Kilobot program's own setup() and
 * loop() for every robot, with that robot's clock, calibration values,
 * light reading and motor registers swapped in around each call.
 *
 * What the twin does not model: delay() takes no time (a program's loop()
 * runs once per clock tick, which is as often as its state can change when
 * it acts on kilo_ticks); the 15 ms spinup kick moves the robot nowhere; IR
 * messages between robots are not delivered; a sleeping robot hears the
 * overhead controller at once rather than on its next 8 s wake-up.
 */
#include <stddef.h>
#include <string.h>

#include "kilolib.h"
#include "kilobot_host.h"

volatile uint32_t kilo_ticks;
volatile uint16_t kilo_tx_period = 3906;
uint16_t kilo_uid;
uint8_t kilo_turn_left;
uint8_t kilo_turn_right;
uint8_t kilo_straight_left;
uint8_t kilo_straight_right;

static void rx_none(message_t *m, distance_measurement_t *d) { (void)m; (void)d; }
static message_t *tx_none(void) { return NULL; }
static void tx_success_none(void) { }

message_rx_t kilo_message_rx = rx_none;
message_tx_t kilo_message_tx = tx_none;
message_tx_success_t kilo_message_tx_success = tx_success_none;

/* The program's main(), renamed by the host build. */
int kilobot_main(void);

static void (*program_setup)(void);
static void (*program_loop)(void);
static kb_swarm_t *cur;
static int32_t ci;

/* A room-temperature reading: the twin has no temperature. */
#define ROOM_TEMPERATURE 300

void kilo_init(void) { }

void kilo_start(void (*setup)(void), void (*loop)(void))
{
    /* Registered, not run: the twin calls them per robot. */
    program_setup = setup;
    program_loop = loop;
}

void delay(uint16_t ms) { (void)ms; }

int16_t get_ambientlight(void) { return cur->light[ci]; }

int16_t get_voltage(void) { return cur->voltage[ci]; }

int16_t get_temperature(void) { return ROOM_TEMPERATURE; }

void set_motors(uint8_t left, uint8_t right)
{
    cur->duty[2 * ci] = left;
    cur->duty[2 * ci + 1] = right;
}

void spinup_motors(void)
{
    set_motors(255, 255);
    cur->spinups[ci]++;
}

void set_color(uint8_t color) { cur->color[ci] = color; }

static void select_robot(kb_swarm_t *s, int32_t i)
{
    const uint8_t *c = s->calib + 4 * i;
    cur = s;
    ci = i;
    kilo_ticks = s->ticks[i];
    kilo_uid = s->uid[i];
    kilo_turn_left = c[0];
    kilo_turn_right = c[1];
    kilo_straight_left = c[2];
    kilo_straight_right = c[3];
    kb_program_select(s->state + (size_t)i * kb_program_state_size());
}

static void run_loop(kb_swarm_t *s, int32_t i)
{
    select_robot(s, i);
    program_loop();
    s->loops[i]++;
}

/* kilolib shows the battery in four colours while in its BATTERY state. */
static uint8_t battery_color(int16_t v)
{
    if (v > 682)
        return RGB(0, 3, 0);
    if (v > 648)
        return RGB(0, 0, 3);
    if (v > 614)
        return RGB(3, 3, 0);
    return RGB(3, 0, 0);
}

size_t kb_state_size(void) { return kb_program_state_size(); }

void kb_boot(kb_swarm_t *s, int32_t i0, int32_t i1)
{
    int32_t i;
    if (program_setup == NULL)
        kilobot_main();
    for (i = i0; i < i1 && i < s->n; i++) {
        memset(s->state + (size_t)i * kb_program_state_size(), 0, kb_program_state_size());
        s->ticks[i] = 0;
        s->duty[2 * i] = s->duty[2 * i + 1] = 0;
        s->motors_on[i] = 0;
        s->color[i] = 0;
        s->fresh[i] = 0;
        s->mode[i] = KB_IDLE;
        select_robot(s, i);
        program_setup();
    }
}

void kb_restart(kb_swarm_t *s)
{
    int32_t i;
    uint32_t t;
    for (i = 0; i < s->n; i++) {
        t = s->ticks[i];
        kb_boot(s, i, i + 1);
        s->ticks[i] = t;
        memset(s->state + (size_t)i * kb_program_state_size(), 0, kb_program_state_size());
        select_robot(s, i);
        program_setup();
        s->motors_on[i] = 1;
        s->mode[i] = KB_RUNNING;
        s->fresh[i] = 1;
    }
}

void kb_message(kb_swarm_t *s, uint8_t type)
{
    int32_t i;
    for (i = 0; i < s->n; i++) {
        if (s->mode[i] == KB_BOOTLOADER)
            continue;  /* only a complete program (a boot) brings it back */
        if (type != RUN && type != READUID && type != CALIB)
            s->motors_on[i] = 0;
        switch (type) {
        case BOOT:
            s->mode[i] = KB_BOOTLOADER;
            s->color[i] = 0;
            break;
        case RESET:
            kb_boot(s, i, i + 1);
            break;
        case SLEEP:
            s->mode[i] = KB_SLEEPING;
            s->color[i] = 0;
            break;
        case WAKEUP:
            s->mode[i] = KB_IDLE;
            break;
        case CHARGE:
            s->mode[i] = KB_CHARGING;
            break;
        case VOLTAGE:
            s->mode[i] = KB_BATTERY;
            s->color[i] = battery_color(s->voltage[i]);
            break;
        case RUN:
            if (s->mode[i] != KB_RUNNING) {
                s->motors_on[i] = 1;
                s->mode[i] = KB_RUNNING;
                s->fresh[i] = 1;
            }
            break;
        default:
            break;
        }
    }
}

int32_t kb_due(const kb_swarm_t *s, double t, double tick_s)
{
    int32_t i, k = 0;
    const double due = t + 1e-9;
    for (i = 0; i < s->n; i++)
        k += s->fresh[i] || s->phase[i] + (double)s->tick_no[i] * tick_s <= due;
    return k;
}

int32_t kb_step(kb_swarm_t *s, double t, double tick_s)
{
    int32_t i, still = 0;
    const double due = t + 1e-9;
    for (i = 0; i < s->n; i++) {
        if (s->fresh[i]) {
            s->fresh[i] = 0;
            if (s->mode[i] == KB_RUNNING)
                run_loop(s, i);
        }
        while (s->phase[i] + (double)s->tick_no[i] * tick_s <= due) {
            s->tick_no[i]++;
            s->ticks[i]++;
            switch (s->mode[i]) {
            case KB_RUNNING:
                run_loop(s, i);
                break;
            case KB_BATTERY:
                s->color[i] = battery_color(s->voltage[i]);
                break;
            case KB_IDLE:
            case KB_CHARGING:
                /* a 1 ms flash every 200 ms: dark to a camera */
                s->color[i] = 0;
                break;
            default:
                break;
            }
        }
        if (s->motors_on[i]) {
            s->out[2 * i] = s->duty[2 * i];
            s->out[2 * i + 1] = s->duty[2 * i + 1];
        } else {
            s->out[2 * i] = s->out[2 * i + 1] = 0;
        }
        s->turn[i] = s->out[2 * i] ? 1.0 : -1.0;
        still += (s->out[2 * i] != 0) == (s->out[2 * i + 1] != 0);
    }
    return still;
}
