//! A SIGKILLed process's iceoryx2 nodes are removed by their ids alone
//! ([`remove_dead_node`]): its ports leave their services, so a topic's one
//! subscriber place (and a semaphore wake-up's one listener place, on its
//! second node) can be taken again, and its shared-memory objects go.
//! The patched iceoryx2 (vendor/README.md) finds its connections by name
//! instead of by listing /dev/shm; this checks that it finds them all.

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use std::process::{Command, Stdio};
use swarm_transport::ports::{SemSvc, semaphore_node};
use swarm_transport::{Namespace, RobotNodes, remove_dead_node};

type Svc = ipc::Service;

/// A one-to-one semaphore wake-up, as physics makes a slot's.
fn wake(node: &Node<SemSvc>) -> iceoryx2::service::port_factory::event::PortFactory<SemSvc> {
    node.service_builder(&"wake".try_into().unwrap())
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .max_nodes(2)
        .open_or_create()
        .unwrap()
}

/// Set for the child process: `<prefix>|<root>|<file>`, the namespace to
/// join and where to say who it is (the test harness captures its stdout).
const CHILD: &str = "SWARM_TEST_DEAD_NODE_CHILD";

fn topic(
    node: &Node<Svc>,
    name: &str,
) -> iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, u64, ()> {
    node.service_builder(&name.try_into().unwrap())
        .publish_subscribe::<u64>()
        .max_publishers(1)
        .max_subscribers(1)
        .open_or_create()
        .unwrap()
}

fn node(ns: &Namespace) -> Node<Svc> {
    NodeBuilder::new()
        .config(&ns.config().unwrap())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .unwrap()
}

/// The robot: publishes on `cmd`, subscribes to `sense`, listens on `wake`
/// (on its semaphore node), says who it is and waits to be killed. Does nothing unless the test below started it.
#[test]
fn child_robot() {
    let Ok(spec) = std::env::var(CHILD) else { return };
    let [prefix, root, file] = spec.splitn(3, '|').collect::<Vec<_>>()[..] else { panic!("{spec}") };
    swarm_transport::sys::die_with_parent(std::os::unix::process::parent_id()).unwrap();
    let ns = Namespace::from_parts(prefix, root);
    let node = node(&ns);
    let publisher = topic(&node, "cmd").publisher_builder().create().unwrap();
    let subscriber = topic(&node, "sense").subscriber_builder().create().unwrap();
    let sem = semaphore_node(&ns.config().unwrap(), "robot").unwrap();
    let listener = wake(&sem).listener_builder().create().unwrap();
    publisher.send_copy(7).unwrap();
    let ids = [
        std::process::id() as u128,
        node.id().value(),
        publisher.id().value(),
        subscriber.id().value(),
        sem.id().value(),
        listener.id().value(),
    ];
    let line: Vec<String> = ids.iter().map(|v| v.to_string()).collect();
    // Written whole under another name, then renamed: never read half-written.
    std::fs::write(format!("{file}.new"), line.join(" ")).unwrap();
    std::fs::rename(format!("{file}.new"), file).unwrap();
    loop {
        std::thread::sleep(std::time::Duration::from_secs(1));
    }
}

/// Kills the robot if the test fails before it does.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The namespace's objects in /dev/shm whose names hold any of `ids`.
fn objects_naming(ns: &Namespace, ids: &[&str]) -> Vec<String> {
    let mut out: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&ns.prefix) && ids.iter().any(|id| n.contains(id)))
        .collect();
    out.sort();
    out
}

#[test]
fn a_killed_nodes_ports_and_objects_go_by_its_id() {
    if std::env::var_os(CHILD).is_some() {
        return;
    }
    let runs = std::env::temp_dir().join(format!("swdn-{}", std::process::id()));
    let (ns, lease) = Namespace::create(&runs, std::process::id()).unwrap();
    let config = ns.config().unwrap();
    let physics = node(&ns);
    let cmd = topic(&physics, "cmd");
    let cmd_sub = cmd.subscriber_builder().create().unwrap();
    let sense = topic(&physics, "sense");
    let sense_pub = sense.publisher_builder().create().unwrap();
    let physics_sem = semaphore_node(&config, "physics").unwrap();
    let wake = wake(&physics_sem);

    let said = runs.join("robot.txt");
    let child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_robot", "--test-threads", "1"])
        .env(CHILD, format!("{}|{}|{}", ns.prefix, ns.root.display(), said.display()))
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let mut child = KillOnDrop(child);
    // A watchdog, not a time limit on the clean-up: a robot that never
    // starts fails the test instead of hanging it.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let said = loop {
        if let Ok(s) = std::fs::read_to_string(&said) {
            break s;
        }
        assert!(std::time::Instant::now() < deadline, "the robot never said who it is");
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    let words: Vec<&str> = said.split_whitespace().collect();
    let (pid, raw) = (words[0].parse::<u32>().unwrap(), words[1].parse::<u128>().unwrap());
    let (pub_id, sub_id) = (words[2], words[3]);
    let (sem_raw, listener_id) = (words[4].parse::<u128>().unwrap(), words[5]);

    // Both sides connected: the robot's command arrives, physics' sense goes out.
    while cmd_sub.receive().unwrap().is_none() {
        assert!(std::time::Instant::now() < deadline, "the robot's command never came");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    sense_pub.send_copy(1).unwrap();
    let before = objects_naming(&ns, &[pub_id, sub_id]);
    assert!(before.len() >= 3, "its data segment and both connections exist: {before:?}");
    let semaphore = objects_naming(&ns, &[listener_id]);
    assert_eq!(semaphore.len(), 1, "its listener's semaphore lives in /dev/shm: {semaphore:?}");

    child.0.kill().unwrap();
    child.0.wait().unwrap();
    assert!(
        sense.subscriber_builder().create().is_err(),
        "the dead robot still holds the topic's one subscriber place before its clean-up"
    );
    assert!(wake.listener_builder().create().is_err(), "the dead robot still holds the wake-up's one listener place");
    assert!(remove_dead_node(&config, pid, RobotNodes::new(raw, sem_raw)), "removed by their ids");
    assert_eq!(objects_naming(&ns, &[listener_id]), Vec::<String>::new(), "its semaphore is gone");
    assert!(wake.listener_builder().create().is_ok(), "a new robot takes the listener place");

    // Physics lets go of its side of each connection when it next looks at
    // the topic's ports (every tick, in a run).
    sense_pub.update_connections().unwrap();
    cmd_sub.update_connections().unwrap();
    assert_eq!(
        objects_naming(&ns, &[pub_id, sub_id]),
        Vec::<String>::new(),
        "its objects are gone (publisher {pub_id}, subscriber {sub_id}; before: {before:?})"
    );
    assert_eq!(cmd.dynamic_config().number_of_publishers(), 0);
    assert!(sense.subscriber_builder().create().is_ok(), "a new robot takes the subscriber place");

    drop((cmd_sub, sense_pub, cmd, sense, physics, wake, physics_sem));
    ns.remove();
    lease.release();
    std::fs::remove_dir_all(&runs).unwrap();
}
