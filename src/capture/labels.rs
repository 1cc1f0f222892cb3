//! Where the operator's labels come from while recording, and what they mean.
//!
//! # What a label applies to
//!
//! The operator chooses the way the robot should go *from where it stands*:
//! Left / Straight / Right / Blocked, or Discard (the view is unusable: a person in front of
//! the lens, the robot being carried). Pause stops writing pairs (the cameras keep running
//! and their pairs are thrown away); Quit ends the recording.
//!
//! - **Continuous recording** (the default): the choice *latches*. Every pair recorded after a
//!   label press carries that label until another label (or Discard) is pressed. Recording
//!   starts with no label (pairs are stored unlabelled, like Discard) until the first press.
//! - **Step mode** (`--step`, one capture per robot step as in the thesis's Appendix B): one
//!   pair is taken when the robot stands still (at the start and after each Ack of a move);
//!   the next label press labels *that* pair, and, when a robot link is given, sends the move
//!   for that label and waits for its Ack before the next pair is taken. Discard drops the
//!   pair and takes a fresh one.
//!
//! Discarded and unlabelled pairs stay in the session (timing, replay, segmenter tests) with
//! no label; `navcam dataset export` skips them.
//!
//! # Inputs
//!
//! All implement [`LabelInput`]: [`GpioLabels`] (five buttons and an optional pause button on
//! embedded-hal 1.0 [`InputPin`]s, each through a clock-driven [`Debouncer`], and a recording
//! LED on an [`OutputPin`]; `rppal` pins on the Pi), [`KeyLabels`] (the terminal in raw mode:
//! `l` `s` `r` `b` `d`, space to pause, `q` to quit), and [`ChannelLabels`] (events sent from
//! another thread, which the dashboard will use).

use crate::clock::Clock;
use crate::nav::Label;
use embedded_hal::digital::{InputPin, OutputPin};
use std::sync::Arc;
use std::sync::mpsc;
use thiserror::Error;

/// What the operator asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LabelEvent {
    /// Left / Straight / Right / Blocked.
    Label(Label),
    /// The current view is unusable.
    Discard,
    /// Pause or resume recording.
    TogglePause,
    /// End the recording.
    Quit,
}

impl LabelEvent {
    /// The button order of [`GpioLabels`] and `capture.button_pins`.
    pub const BUTTONS: [LabelEvent; 5] = [
        LabelEvent::Label(Label::Left),
        LabelEvent::Label(Label::Straight),
        LabelEvent::Label(Label::Right),
        LabelEvent::Label(Label::Blocked),
        LabelEvent::Discard,
    ];
}

/// The terminal key for each event: `l` `s` `r` `b` `d`, space, `q` (and Ctrl-C, Ctrl-D or
/// Escape to quit, since raw mode turns off the terminal's own interrupt).
pub fn event_for_key(byte: u8) -> Option<LabelEvent> {
    Some(match byte.to_ascii_lowercase() {
        b'l' => LabelEvent::Label(Label::Left),
        b's' => LabelEvent::Label(Label::Straight),
        b'r' => LabelEvent::Label(Label::Right),
        b'b' => LabelEvent::Label(Label::Blocked),
        b'd' => LabelEvent::Discard,
        b' ' | b'p' => LabelEvent::TogglePause,
        b'q' | 0x03 | 0x04 | 0x1b => LabelEvent::Quit,
        _ => return None,
    })
}

/// What the recorder shows on the LED.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Indicator {
    /// Writing pairs: LED on.
    Recording,
    /// Paused, waiting (step mode between captures), or stopped: LED off.
    Idle,
}

/// A label input failed (a GPIO read error, a closed terminal).
#[derive(Debug, Error)]
pub enum LabelError {
    #[error("GPIO pin {pin}: {reason}")]
    Gpio { pin: String, reason: String },
    #[error("terminal: {0}")]
    Terminal(#[source] std::io::Error),
}

/// A source of operator events.
pub trait LabelInput {
    /// The next event, if one happened; never blocks.
    fn poll(&mut self) -> Result<Option<LabelEvent>, LabelError>;
    /// Shows the recording state (an LED); inputs without one ignore it.
    fn indicate(&mut self, _state: Indicator) -> Result<(), LabelError> {
        Ok(())
    }
}

/// No operator: no events.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoLabels;

impl LabelInput for NoLabels {
    fn poll(&mut self) -> Result<Option<LabelEvent>, LabelError> {
        Ok(None)
    }
}

/// Events sent from another thread (the dashboard's label buttons, tests).
#[derive(Debug)]
pub struct ChannelLabels {
    rx: mpsc::Receiver<LabelEvent>,
}

impl ChannelLabels {
    /// The input and the sender to feed it.
    pub fn new() -> (mpsc::Sender<LabelEvent>, ChannelLabels) {
        let (tx, rx) = mpsc::channel();
        (tx, ChannelLabels { rx })
    }
}

impl LabelInput for ChannelLabels {
    fn poll(&mut self) -> Result<Option<LabelEvent>, LabelError> {
        match self.rx.try_recv() {
            Ok(e) => Ok(Some(e)),
            Err(mpsc::TryRecvError::Empty) => Ok(None),
            // The sender went away: nobody can label any more.
            Err(mpsc::TryRecvError::Disconnected) => Ok(Some(LabelEvent::Quit)),
        }
    }
}

/// A debounced button edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Edge {
    Pressed,
    Released,
}

/// A switch debouncer driven by time: the debounced state changes only after the raw input
/// has held the new level for `stable_us` without interruption.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Debouncer {
    stable_us: u64,
    state: bool,
    candidate: bool,
    since_us: u64,
}

impl Debouncer {
    /// Starts released.
    pub fn new(stable_us: u64) -> Self {
        Debouncer {
            stable_us,
            state: false,
            candidate: false,
            since_us: 0,
        }
    }

    /// The debounced level (true = pressed).
    pub fn pressed(&self) -> bool {
        self.state
    }

    /// Feeds one raw sample (true = pressed) taken at `now_us`.
    pub fn update(&mut self, raw: bool, now_us: u64) -> Option<Edge> {
        if raw != self.candidate {
            self.candidate = raw;
            self.since_us = now_us;
        }
        if self.candidate != self.state && now_us.saturating_sub(self.since_us) >= self.stable_us {
            self.state = self.candidate;
            return Some(if self.state {
                Edge::Pressed
            } else {
                Edge::Released
            });
        }
        None
    }
}

/// Label buttons and the recording LED on embedded-hal pins.
pub struct GpioLabels<I: InputPin, O: OutputPin> {
    buttons: Vec<(I, LabelEvent, Debouncer)>,
    led: Option<O>,
    active_low: bool,
    clock: Arc<dyn Clock>,
    /// Presses seen in one poll beyond the first, delivered by later polls.
    queued: heapless::Deque<LabelEvent, 8>,
    led_on: Option<bool>,
}

impl<I: InputPin, O: OutputPin> GpioLabels<I, O> {
    /// `buttons` in [`LabelEvent::BUTTONS`] order (Left, Straight, Right, Blocked, Discard),
    /// then optionally a pause button; `active_low` for buttons that pull the pin to ground
    /// (with the internal pull-up).
    pub fn new(
        buttons: Vec<(I, LabelEvent)>,
        led: Option<O>,
        active_low: bool,
        debounce: std::time::Duration,
        clock: Arc<dyn Clock>,
    ) -> Self {
        let us = debounce.as_micros() as u64;
        GpioLabels {
            buttons: buttons
                .into_iter()
                .map(|(p, e)| (p, e, Debouncer::new(us)))
                .collect(),
            led,
            active_low,
            clock,
            queued: heapless::Deque::new(),
            led_on: None,
        }
    }

    /// Gives the pins back (tests check their expectations with it).
    pub fn into_pins(self) -> (Vec<I>, Option<O>) {
        (
            self.buttons.into_iter().map(|(p, _, _)| p).collect(),
            self.led,
        )
    }
}

fn gpio_err(pin: String, e: impl embedded_hal::digital::Error) -> LabelError {
    LabelError::Gpio {
        pin,
        reason: format!("{:?}: {e:?}", e.kind()),
    }
}

impl<I: InputPin, O: OutputPin> LabelInput for GpioLabels<I, O> {
    fn poll(&mut self) -> Result<Option<LabelEvent>, LabelError> {
        let now = self.clock.now_us();
        for (i, (pin, event, deb)) in self.buttons.iter_mut().enumerate() {
            let high = pin
                .is_high()
                .map_err(|e| gpio_err(format!("button {i} ({event:?})"), e))?;
            if deb.update(high != self.active_low, now) == Some(Edge::Pressed) {
                // A full queue means the operator is hammering buttons; drop the extra.
                let _ = self.queued.push_back(*event);
            }
        }
        Ok(self.queued.pop_front())
    }

    fn indicate(&mut self, state: Indicator) -> Result<(), LabelError> {
        let on = state == Indicator::Recording;
        if self.led_on == Some(on) {
            return Ok(());
        }
        if let Some(led) = self.led.as_mut() {
            let r = if on { led.set_high() } else { led.set_low() };
            r.map_err(|e| gpio_err("LED".into(), e))?;
        }
        self.led_on = Some(on);
        Ok(())
    }
}

/// Keys from the terminal, which is put in raw mode (no echo, no line buffering, reads that
/// never block) until this is dropped.
pub struct KeyLabels {
    fd: i32,
    saved: Option<libc::termios>,
}

impl KeyLabels {
    /// Raw mode on standard input. Fails when standard input is not a terminal.
    pub fn stdin() -> Result<KeyLabels, LabelError> {
        let fd = libc::STDIN_FILENO;
        // SAFETY: isatty only inspects the descriptor.
        if unsafe { libc::isatty(fd) } != 1 {
            return Err(LabelError::Terminal(std::io::Error::other(
                "standard input is not a terminal (use --labels none or gpio)",
            )));
        }
        // SAFETY: termios is plain old data; tcgetattr fills it for a terminal descriptor.
        let mut t: libc::termios = unsafe { std::mem::zeroed() };
        if unsafe { libc::tcgetattr(fd, &mut t) } != 0 {
            return Err(LabelError::Terminal(std::io::Error::last_os_error()));
        }
        let saved = t;
        t.c_lflag &= !(libc::ICANON | libc::ECHO | libc::ISIG | libc::IEXTEN);
        t.c_iflag &= !(libc::IXON | libc::ICRNL);
        t.c_cc[libc::VMIN] = 0;
        t.c_cc[libc::VTIME] = 0;
        // SAFETY: `t` is a valid termios derived from the current one.
        if unsafe { libc::tcsetattr(fd, libc::TCSANOW, &t) } != 0 {
            return Err(LabelError::Terminal(std::io::Error::last_os_error()));
        }
        Ok(KeyLabels {
            fd,
            saved: Some(saved),
        })
    }
}

impl LabelInput for KeyLabels {
    fn poll(&mut self) -> Result<Option<LabelEvent>, LabelError> {
        loop {
            let mut b = 0u8;
            // SAFETY: reads at most one byte into a valid buffer; VMIN = VTIME = 0 makes it
            // return at once.
            let n = unsafe { libc::read(self.fd, (&mut b as *mut u8).cast(), 1) };
            if n < 0 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::Interrupted {
                    continue;
                }
                return Err(LabelError::Terminal(e));
            }
            if n == 0 {
                return Ok(None);
            }
            if let Some(ev) = event_for_key(b) {
                return Ok(Some(ev));
            }
        }
    }
}

impl Drop for KeyLabels {
    fn drop(&mut self) {
        if let Some(t) = self.saved.take() {
            // SAFETY: restores the settings read in `stdin`.
            unsafe {
                libc::tcsetattr(self.fd, libc::TCSANOW, &t);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;
    use embedded_hal_mock::eh1::digital::{Mock as PinMock, State, Transaction as T};
    use std::time::Duration;

    #[test]
    fn keys_map_to_events() {
        assert_eq!(event_for_key(b'l'), Some(LabelEvent::Label(Label::Left)));
        assert_eq!(
            event_for_key(b'S'),
            Some(LabelEvent::Label(Label::Straight))
        );
        assert_eq!(event_for_key(b'r'), Some(LabelEvent::Label(Label::Right)));
        assert_eq!(event_for_key(b'b'), Some(LabelEvent::Label(Label::Blocked)));
        assert_eq!(event_for_key(b'd'), Some(LabelEvent::Discard));
        assert_eq!(event_for_key(b' '), Some(LabelEvent::TogglePause));
        assert_eq!(event_for_key(b'q'), Some(LabelEvent::Quit));
        assert_eq!(
            event_for_key(0x03),
            Some(LabelEvent::Quit),
            "Ctrl-C in raw mode"
        );
        assert_eq!(event_for_key(b'x'), None);
    }

    #[test]
    fn debouncer_ignores_bounces_shorter_than_the_window() {
        let mut d = Debouncer::new(20_000);
        // Contact bounce: 1 ms pulses for 6 ms, then held.
        let mut edges = Vec::new();
        for (t, raw) in [
            (0, true),
            (1_000, false),
            (2_000, true),
            (3_000, false),
            (5_000, true),
            (10_000, true),
            (24_000, true),
            (25_000, true),
        ] {
            if let Some(e) = d.update(raw, t) {
                edges.push((t, e));
            }
        }
        assert_eq!(edges, vec![(25_000, Edge::Pressed)]);
        assert!(d.pressed());
        // A 5 ms glitch while held does not release it; a real release does, once.
        assert_eq!(d.update(false, 30_000), None);
        assert_eq!(d.update(true, 35_000), None);
        assert_eq!(d.update(true, 60_000), None);
        assert_eq!(d.update(false, 70_000), None);
        assert_eq!(d.update(false, 89_999), None);
        assert_eq!(d.update(false, 90_000), Some(Edge::Released));
        assert_eq!(d.update(false, 200_000), None);
    }

    #[test]
    fn gpio_buttons_are_debounced_and_the_led_follows_the_state() {
        let clock = Arc::new(ManualClock::new());
        // Active-low buttons: high = released. Left bounces then is held; Discard is pressed
        // for a single sample only (noise) and must not count.
        let polls = 6;
        let left: Vec<T> = [
            State::Low,
            State::High,
            State::Low,
            State::Low,
            State::Low,
            State::High,
        ]
        .into_iter()
        .map(T::get)
        .collect();
        let high = || (0..polls).map(|_| T::get(State::High)).collect::<Vec<_>>();
        let mut discard = high();
        discard[2] = T::get(State::Low);
        let pins = vec![
            (PinMock::new(&left), LabelEvent::Label(Label::Left)),
            (PinMock::new(&high()), LabelEvent::Label(Label::Straight)),
            (PinMock::new(&high()), LabelEvent::Label(Label::Right)),
            (PinMock::new(&high()), LabelEvent::Label(Label::Blocked)),
            (PinMock::new(&discard), LabelEvent::Discard),
        ];
        let led = PinMock::new(&[T::set(State::High), T::set(State::Low)]);
        let mut g = GpioLabels::new(
            pins,
            Some(led),
            true,
            Duration::from_millis(20),
            clock.clone(),
        );
        let mut events = Vec::new();
        for _ in 0..polls {
            if let Some(e) = g.poll().unwrap() {
                events.push((clock.now_us(), e));
            }
            clock.advance(Duration::from_millis(10));
        }
        // Left went low for good at 20 ms and was stable 20 ms later, at 40 ms.
        assert_eq!(events, vec![(40_000, LabelEvent::Label(Label::Left))]);
        g.indicate(Indicator::Recording).unwrap();
        g.indicate(Indicator::Recording).unwrap(); // no second write
        g.indicate(Indicator::Idle).unwrap();
        let (pins, led) = g.into_pins();
        for mut p in pins {
            p.done();
        }
        led.unwrap().done();
    }

    #[test]
    fn gpio_read_errors_name_the_button() {
        use embedded_hal_mock::eh1::MockError;
        let clock = Arc::new(ManualClock::new());
        let bad = PinMock::new(&[
            T::get(State::High).with_error(MockError::Io(std::io::ErrorKind::BrokenPipe))
        ]);
        let mut g: GpioLabels<PinMock, PinMock> = GpioLabels::new(
            vec![(bad, LabelEvent::Label(Label::Right))],
            None,
            true,
            Duration::from_millis(20),
            clock,
        );
        let e = g.poll().unwrap_err().to_string();
        assert!(e.contains("Right") && e.contains("BrokenPipe"), "{e}");
        let (pins, _) = g.into_pins();
        for mut p in pins {
            p.done();
        }
    }

    #[test]
    fn a_channel_feeds_events_and_quits_when_its_sender_goes() {
        let (tx, mut rx) = ChannelLabels::new();
        assert_eq!(rx.poll().unwrap(), None);
        tx.send(LabelEvent::Label(Label::Blocked)).unwrap();
        assert_eq!(rx.poll().unwrap(), Some(LabelEvent::Label(Label::Blocked)));
        drop(tx);
        assert_eq!(rx.poll().unwrap(), Some(LabelEvent::Quit));
    }
}
