/*
 * Kilobot phototaxis with one light sensor and no bearing.
 *
 * The robot pivots about a leg (one motor on) and compares light readings
 * over time: it keeps turning the same way while the reading holds or
 * improves, remembering the best reading since its last reversal; when a
 * reading falls PHOTOTAXIS_DROP_PERMILLE below that best it pivots the other
 * way and starts remembering afresh. The heading swings about the bearing of
 * the light and the path zigzags towards it.
 *
 * The overhead controller starts (RUN), pauses, resets and puts the robot to
 * sleep; kilolib handles those messages itself and calls loop() only while
 * the program runs.
 */
#include <kilolib.h>

#include "phototaxis.h"

static phototaxis_t the_robot;
phototaxis_t *robot = &the_robot;

/* Start the motor of the pivot in `turn` at its calibrated duty cycle. A
 * motor coming on from rest needs the full-power kick of spinup_motors(). */
static void pivot(int8_t turn)
{
    spinup_motors();
    if (turn == PHOTOTAXIS_LEFT)
        set_motors(kilo_turn_left, 0);
    else
        set_motors(0, kilo_turn_right);
    robot->moving = 1;
}

void setup(void)
{
    robot->best = -1;
    /* Half of a swarm starts each way, by the parity of the robot's id. */
    robot->turn = (kilo_uid & 1) ? PHOTOTAXIS_RIGHT : PHOTOTAXIS_LEFT;
    robot->moving = 0;
    /* The first reading is taken on a sensing tick after this one. */
    robot->sensed_at = kilo_ticks;
    robot->seen_at = kilo_ticks;
}

void loop(void)
{
    uint32_t now = kilo_ticks;
    int16_t light;

    /* After a pause (kilolib switched the motors off and loop() did not run
     * for a while) the motor needs its kick again. */
    if (now - robot->seen_at > 1)
        robot->moving = 0;
    robot->seen_at = now;
    if (!robot->moving) {
        set_color(RGB(PHOTOTAXIS_LED_R, PHOTOTAXIS_LED_G, PHOTOTAXIS_LED_B));
        pivot(robot->turn);
    }

    if (now == robot->sensed_at || now % PHOTOTAXIS_SENSE_TICKS != 0)
        return;
    light = get_ambientlight();
    if (light < 0)  /* the ADC was busy with an incoming message: next loop */
        return;
    robot->sensed_at = now;

    if (robot->best >= 0 &&
        (int32_t)light * 1000 < (int32_t)robot->best * (1000 - PHOTOTAXIS_DROP_PERMILLE)) {
        robot->turn = (int8_t)-robot->turn;
        robot->best = light;
        pivot(robot->turn);
    } else if (light > robot->best) {
        robot->best = light;
    }
}

int main(void)
{
    kilo_init();
    kilo_start(setup, loop);
    return 0;
}
